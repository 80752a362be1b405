//! Pictures of a scene: the BEV map (lanes, drivable area, agents and their futures, ego
//! history and GT future), the LiDAR raster and the camera image, side by side.

use crate::example::{lidar_bev, ExampleConfig};
use crate::geometry::box_corners;
use crate::raster::{ground_grid, EgoGrid, GROUND_CROSSWALK, GROUND_MARKING, GROUND_ROAD};
use crate::scene::{AgentClass, Scene};
use image::{Rgb, RgbImage};
use tisa_core::Pose2;

/// The BEV scene picture, `size` pixels square, covering ±`range` m around the ego (forward up).
pub fn bev_picture(scene: &Scene, size: usize, range: f64) -> RgbImage {
    let res = 2.0 * range / size as f64;
    let ground = ground_grid(&scene.map, &scene.ego.pose, size, res);
    let mut img = RgbImage::new(size as u32, size as u32);
    for (i, v) in ground.data.iter().enumerate() {
        let c = match *v {
            GROUND_ROAD => [70, 70, 75],
            GROUND_MARKING => [235, 235, 235],
            GROUND_CROSSWALK => [200, 200, 190],
            _ => [150, 165, 140],
        };
        img.put_pixel((i % size) as u32, (i / size) as u32, Rgb(c));
    }
    let ego = scene.ego.pose;
    let grid = EgoGrid::new(size, res);
    let plot = |img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]| {
        if let Some((r, col)) = grid.cell(x, y) {
            img.put_pixel(col as u32, r as u32, Rgb(c));
        }
    };
    let fill_box = |img: &mut RgbImage, center: &Pose2, l: f64, w: f64, c: [u8; 3]| {
        let mut g = EgoGrid::new(size, res);
        g.fill_polygon(&box_corners(center, l, w), 1);
        for (i, v) in g.data.iter().enumerate() {
            if *v == 1 {
                img.put_pixel((i % size) as u32, (i / size) as u32, Rgb(c));
            }
        }
    };
    for a in &scene.agents {
        let colour = match (a.class, a.is_static) {
            (_, true) => [120, 120, 200],
            (AgentClass::Vehicle, _) => [60, 110, 230],
            (AgentClass::Pedestrian, _) => [240, 150, 30],
            (AgentClass::Cyclist, _) => [170, 60, 200],
            (AgentClass::StaticObject, _) => [250, 120, 0],
        };
        fill_box(&mut img, &ego.relative(&a.state.pose), a.length, a.width, colour);
        for (k, s) in a.future.iter().enumerate().step_by(5) {
            let p = ego.relative(&s.pose);
            let fade = 255 - (k * 3).min(150) as u8;
            plot(&mut img, p.x, p.y, [fade / 3, fade / 2, fade]);
        }
    }
    let v = scene.ego.vehicle;
    fill_box(
        &mut img,
        &v.center(&Pose2::default()),
        v.length(),
        v.width,
        [230, 40, 40],
    );
    for s in &scene.ego.history {
        let p = ego.relative(&s.pose);
        plot(&mut img, p.x, p.y, [255, 200, 200]);
    }
    for s in &scene.ego.future {
        let p = ego.relative(&s.pose);
        for (dx, dy) in [(0.0, 0.0), (res, 0.0), (0.0, res)] {
            plot(&mut img, p.x + dx, p.y + dy, [255, 230, 0]);
        }
    }
    img
}

/// The LiDAR BEV raster as a picture: obstacles red, ground returns green (intensity blue).
pub fn lidar_picture(scene: &Scene, cfg: &ExampleConfig) -> RgbImage {
    let bev = lidar_bev(scene, cfg);
    let n = bev.size;
    let mut img = RgbImage::new(n as u32, n as u32);
    for r in 0..n {
        for c in 0..n {
            let above = bev.get(0, r, c);
            let ground = bev.get(1, r, c);
            let inten = if bev.channels > 2 { bev.get(2, r, c) } else { 0.0 };
            let px = [(above * 255.0) as u8, (ground * 200.0) as u8, (inten * 255.0) as u8];
            img.put_pixel(c as u32, r as u32, Rgb(px));
        }
    }
    img
}

/// BEV scene, LiDAR raster and camera image side by side (the camera below when wide).
pub fn show(scene: &Scene, cfg: &ExampleConfig) -> RgbImage {
    let n = cfg.bev.size as u32;
    let bev = bev_picture(scene, n as usize, cfg.bev.range());
    let lidar = lidar_picture(scene, cfg);
    let cam_cfg = cfg.camera.clone().unwrap_or_default();
    let cam = crate::camera::render(scene, &cam_cfg);
    let (cw, ch) = (cam.width as u32, cam.height as u32);
    let width = (2 * n + 8).max(cw);
    let mut img = RgbImage::from_pixel(width, n + 8 + ch, Rgb([255, 255, 255]));
    image::imageops::overlay(&mut img, &bev, 0, 0);
    image::imageops::overlay(&mut img, &lidar, (n + 8) as i64, 0);
    for y in 0..ch {
        for x in 0..cw {
            let px =
                [0, 1, 2].map(|c| (cam.data[((c * cam.height) + y as usize) * cam.width + x as usize] * 255.0) as u8);
            img.put_pixel(x, n + 8 + y, Rgb(px));
        }
    }
    img
}
