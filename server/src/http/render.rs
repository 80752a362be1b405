//! `POST /v1/render`: what the model sees of a request, as a PNG — so that a converter from a
//! simulator's state to a `scene` (or to `sensors`, or its own `features`) can be checked by eye.
//!
//! The picture is the encoder's input tensors themselves, one grey panel per BEV channel from
//! left to right (channel order as in the manifest: obstacle returns, ground returns, then the
//! ground intensity and the past sweep's obstacle returns where the model has them), each pixel
//! the tensor's value × 255, panels apart by a white gap; the camera image, where the model takes
//! one, below them. Nothing is drawn over the tensors.

use super::error::ApiError;
use image::{ImageFormat, Rgb, RgbImage};
use std::io::Cursor;
use tisa_runtime::{EncoderInput, Tensor};

/// Pixels between two panels.
pub const GAP: u32 = 4;

/// The PNG of a request's encoder inputs (batch of one).
pub fn input_png(input: &EncoderInput) -> Result<Vec<u8>, ApiError> {
    let picture = input_picture(input)?;
    let mut png = Cursor::new(Vec::new());
    picture
        .write_to(&mut png, ImageFormat::Png)
        .map_err(|e| ApiError::internal(format!("encoding the PNG: {e}")))?;
    Ok(png.into_inner())
}

/// [C, H, W] of a batch-of-one tensor, checked against its data.
fn chw(t: &Tensor, name: &str) -> Result<(usize, usize, usize), ApiError> {
    match t.shape[..] {
        [1, c, h, w] if c * h * w == t.data.len() => Ok((c, h, w)),
        _ => Err(ApiError::internal(format!(
            "{name} has shape {:?} for {} values, not [1, C, H, W]",
            t.shape,
            t.data.len()
        ))),
    }
}

fn grey(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

pub fn input_picture(input: &EncoderInput) -> Result<RgbImage, ApiError> {
    let (channels, rows, cols) = chw(&input.lidar_bev, "lidar_bev")?;
    let camera = input
        .camera
        .as_ref()
        .map(|c| chw(c, "camera").map(|s| (c, s)))
        .transpose()?;
    let bev_width = channels as u32 * cols as u32 + (channels as u32).saturating_sub(1) * GAP;
    let (cam_width, cam_height) = camera.map_or((0, 0), |(_, (_, h, w))| (w as u32, h as u32 + GAP));
    let mut img = RgbImage::from_pixel(bev_width.max(cam_width), rows as u32 + cam_height, Rgb([255, 255, 255]));
    let data = &input.lidar_bev.data;
    for c in 0..channels {
        let left = c as u32 * (cols as u32 + GAP);
        for r in 0..rows {
            for col in 0..cols {
                let v = grey(data[(c * rows + r) * cols + col]);
                img.put_pixel(left + col as u32, r as u32, Rgb([v, v, v]));
            }
        }
    }
    if let Some((cam, (3, h, w))) = camera {
        let top = rows as u32 + GAP;
        for y in 0..h {
            for x in 0..w {
                let px = [0, 1, 2].map(|ch| grey(cam.data[(ch * h + y) * w + x]));
                img.put_pixel(x as u32, top + y as u32, Rgb(px));
            }
        }
    } else if let Some((_, (channels, _, _))) = camera {
        return Err(ApiError::internal(format!("camera has {channels} channels, not 3")));
    }
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(shape: Vec<usize>) -> Tensor {
        let n = shape.iter().product::<usize>();
        Tensor {
            shape,
            data: (0..n).map(|i| (i % 7) as f32 / 6.0).collect(),
        }
    }

    #[test]
    fn every_channel_is_a_panel_of_its_values_and_the_camera_lies_below() {
        let input = EncoderInput {
            lidar_bev: tensor(vec![1, 3, 4, 5]),
            camera: Some(tensor(vec![1, 3, 2, 6])),
            status: tensor(vec![1, 8]),
        };
        let img = input_picture(&input).unwrap();
        // 3 panels of 5 columns and 2 gaps; 4 rows, a gap, 2 camera rows.
        assert_eq!(img.dimensions(), (3 * 5 + 2 * GAP, 4 + GAP + 2));
        let bev = &input.lidar_bev.data;
        for c in 0..3 {
            for r in 0..4 {
                for col in 0..5 {
                    let want = grey(bev[(c * 4 + r) * 5 + col]);
                    let got = img.get_pixel(c as u32 * (5 + GAP) + col as u32, r as u32);
                    assert_eq!(got.0, [want; 3], "channel {c} row {r} col {col}");
                }
            }
        }
        assert_eq!(img.get_pixel(5, 0).0, [255; 3], "the gap");
        let cam = &input.camera.as_ref().unwrap().data;
        let px = img.get_pixel(4, 4 + GAP + 1).0;
        assert_eq!(px, [0, 1, 2].map(|ch| grey(cam[(ch * 2 + 1) * 6 + 4])));
        // And it is a PNG that decodes to the same picture.
        let png = input_png(&input).unwrap();
        let back = image::load_from_memory_with_format(&png, ImageFormat::Png)
            .unwrap()
            .to_rgb8();
        assert_eq!(back, img);
    }

    #[test]
    fn a_tensor_that_is_not_one_scene_is_an_error_not_a_panic() {
        let input = EncoderInput {
            lidar_bev: Tensor {
                shape: vec![2, 2, 4, 4],
                data: vec![0.0; 64],
            },
            camera: None,
            status: tensor(vec![1, 8]),
        };
        assert!(input_picture(&input).unwrap_err().message.contains("lidar_bev"));
    }
}
