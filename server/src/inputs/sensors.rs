//! Raw sensors → the encoder's image inputs: LiDAR points through `tisa_core`'s BEV builder, a
//! PNG/JPEG camera image decoded, resized to the model's camera size and scaled to [0, 1].

use super::error::InputError;
use image::imageops::FilterType;
use tisa_core::bev::{build_bev_with_past, BevConfig, LidarPoint};
use tisa_runtime::Tensor;

/// The `lidar_bev` input [1, C, H, W] from points in the ego frame (and, for a model with the
/// past-sweep channel, the earlier sweep's, moved into the ego frame at t).
pub fn lidar_tensor(points: &[LidarPoint], past: &[LidarPoint], cfg: &BevConfig) -> Tensor {
    let bev = build_bev_with_past(points, past, cfg);
    Tensor {
        shape: vec![1, bev.channels, bev.size, bev.size],
        data: bev.data,
    }
}

/// Largest image side accepted before decoding (pixels).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Decodes a PNG or JPEG and returns the `camera` input [1, 3, height, width], RGB in [0, 1]
/// (resized with a triangle filter when the image is not already that size).
pub fn camera_tensor(bytes: &[u8], width: usize, height: usize, field: &str) -> Result<Tensor, InputError> {
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| InputError::invalid(field, format!("cannot read the image: {e}")))?;
    match reader.format() {
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => {}
        _ => return Err(InputError::invalid(field, "must be a PNG or JPEG image")),
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(512 << 20);
    reader.limits(limits);
    let img = reader
        .decode()
        .map_err(|e| InputError::invalid(field, format!("cannot decode the image: {e}")))?;
    let rgb = img.to_rgb8();
    let rgb = if rgb.width() as usize == width && rgb.height() as usize == height {
        rgb
    } else {
        image::imageops::resize(&rgb, width as u32, height as u32, FilterType::Triangle)
    };
    let plane = width * height;
    let mut data = vec![0.0f32; 3 * plane];
    for (i, px) in rgb.pixels().enumerate() {
        for c in 0..3 {
            data[c * plane + i] = px.0[c] as f32 / 255.0;
        }
    }
    Ok(Tensor {
        shape: vec![1, 3, height, width],
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = image::RgbImage::from_fn(w, h, |x, _| image::Rgb([if x == 0 { 255 } else { 0 }, 51, 0]));
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .unwrap();
        out
    }

    #[test]
    fn png_becomes_planar_rgb() {
        let t = camera_tensor(&png(4, 2), 4, 2, "c").unwrap();
        assert_eq!(t.shape, vec![1, 3, 2, 4]);
        assert_eq!(t.data[0], 1.0);
        assert_eq!(t.data[1], 0.0);
        assert!((t.data[8] - 0.2).abs() < 1e-6);
        let resized = camera_tensor(&png(8, 4), 4, 2, "c").unwrap();
        assert_eq!(resized.data.len(), 24);
    }

    #[test]
    fn garbage_is_refused() {
        assert_eq!(
            camera_tensor(b"not an image", 4, 2, "sensors.camera")
                .unwrap_err()
                .field(),
            Some("sensors.camera")
        );
        let mut broken = png(4, 2);
        broken.truncate(30);
        assert!(camera_tensor(&broken, 4, 2, "c").is_err());
    }

    #[test]
    fn lidar_goes_through_the_core_builder() {
        let cfg = BevConfig {
            size: 8,
            resolution: 1.0,
            ..Default::default()
        };
        let t = lidar_tensor(
            &[LidarPoint {
                x: 3.5,
                y: 3.5,
                z: 1.0,
                intensity: 0.0,
            }],
            &[],
            &cfg,
        );
        assert_eq!(t.shape, vec![1, 2, 8, 8]);
        assert_eq!(t.data[0], 0.2);
    }
}
