//! The sensor model: noise grows with distance as configured, edges and grazing surfaces lose
//! returns, and the `real` domain differs measurably from `synthetic`.

use physcell::config::Domain;
use physcell::config::load_camera;
use physcell::sim::{CleanImages, apply_sensor_model, object_of_instance};

fn domain(name: &str) -> Domain {
    Domain::load(&crate::common::repo().join(format!("sim/domains/{name}.toml"))).unwrap()
}

fn camera() -> physcell::config::CameraIntrinsics {
    load_camera(&crate::common::repo().join("calib/sim-cell/camera.toml")).unwrap()
}

/// The sensor model's raw depth and RGB for `clean`.
fn sense(
    d: &Domain,
    cam: &physcell::config::CameraIntrinsics,
    clean: CleanImages<'_>,
    seed: u64,
) -> (Vec<u16>, Vec<u8>) {
    let n = clean.depth.len();
    let (mut raw, mut out) = (vec![0u16; n], vec![0u8; n * 3]);
    apply_sensor_model(d, cam, clean, seed, &mut raw, &mut out);
    (raw, out)
}

/// Runs the model on a constant-depth image and returns (mean, std) of the depth error, m,
/// and the fraction of missing pixels.
fn flat_stats(d: &Domain, z: f32, seed: u64) -> (f64, f64, f64) {
    let cam = camera();
    let n = (cam.width * cam.height) as usize;
    let depth = vec![z; n];
    let ids = vec![1u16; n];
    let rgb = vec![128u8; n * 3];
    let (raw, _) = sense(
        d,
        &cam,
        CleanImages {
            depth: &depth,
            instance: &ids,
            rgb: &rgb,
            object_of_instance: &[],
        },
        seed,
    );
    let errs: Vec<f64> = raw
        .iter()
        .filter(|&&r| r > 0)
        .map(|&r| r as f64 * cam.depth_scale / 1000.0 - z as f64)
        .collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errs.len() as f64).sqrt();
    (mean, std, 1.0 - errs.len() as f64 / n as f64)
}

#[test]
fn depth_noise_follows_sigma_a_plus_b_z_squared() {
    let d = domain("real");
    for z in [0.5f32, 1.5] {
        let (mean, std, missing) = flat_stats(&d, z, 1);
        let expected = d.depth.noise_a + d.depth.noise_b * (z as f64).powi(2);
        assert!(
            (std - expected).abs() < 0.05 * expected,
            "z = {z}: std {std} vs {expected}"
        );
        assert!(mean.abs() < 0.05 * expected, "biased: {mean}");
        assert!(
            (missing - d.depth.random_dropout).abs() < 0.004,
            "missing {missing}"
        );
    }
}

#[test]
fn depth_is_quantised_to_the_depth_scale_and_out_of_range_is_missing() {
    // Without noise or dropout, every return is the true depth rounded to the camera's
    // depth unit: 1 mm and 0.1 mm steps, at depths between two steps.
    let mut exact = domain("synthetic");
    exact.depth.noise_a = 0.0;
    exact.depth.noise_b = 0.0;
    exact.depth.random_dropout = 0.0;
    for scale in [1.0, 0.1] {
        let mut cam = camera();
        cam.depth_scale = scale;
        let n = (cam.width * cam.height) as usize;
        for z in [0.73321f32, 0.73379, 1.23456] {
            let (raw, _) = sense(
                &exact,
                &cam,
                CleanImages {
                    depth: &vec![z; n],
                    instance: &vec![1u16; n],
                    rgb: &vec![128u8; n * 3],
                    object_of_instance: &[],
                },
                4,
            );
            let step = (f64::from(z) * 1000.0 / scale).round() as u16;
            assert!(
                raw.iter().all(|&r| r == step),
                "z {z} m at {scale} mm: want {step}, got {:?}",
                raw.iter().find(|&&r| r != step)
            );
        }
    }

    let d = domain("synthetic");
    let (_, _, missing) = flat_stats(&d, (d.depth.max_range + 0.5) as f32, 2);
    assert_eq!(missing, 1.0);
    let (_, _, missing) = flat_stats(&d, (d.depth.min_range * 0.5) as f32, 2);
    assert_eq!(missing, 1.0);
}

#[test]
fn far_side_of_depth_edges_and_grazing_surfaces_lose_returns() {
    let cam = camera();
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut d = domain("real");
    d.depth.random_dropout = 0.0;
    // Left half at 0.5 m, right half at 0.8 m: the column right of the edge is the far side.
    let depth: Vec<f32> = (0..w * h)
        .map(|i| if i % w < w / 2 { 0.5 } else { 0.8 })
        .collect();
    let ids = vec![1u16; w * h];
    let rgb = vec![100u8; w * h * 3];
    let (raw, _) = sense(
        &d,
        &cam,
        CleanImages {
            depth: &depth,
            instance: &ids,
            rgb: &rgb,
            object_of_instance: &[],
        },
        3,
    );
    let far_edge_lost =
        (1..h - 1).filter(|y| raw[y * w + w / 2] == 0).count() as f64 / (h - 2) as f64;
    let near_edge_lost = (1..h - 1).filter(|y| raw[y * w + w / 2 - 1] == 0).count();
    assert!(
        (far_edge_lost - d.depth.discontinuity_dropout).abs() < 0.1,
        "far side lost {far_edge_lost}"
    );
    assert_eq!(
        near_edge_lost, 0,
        "the near side of an edge keeps its returns"
    );

    // A plane steeply tilted about the y axis: the viewing angle varies across the image.
    // Pixels seeing it beyond real's grazing limit return nothing; well inside it they do.
    let tilt = 80f64.to_radians();
    let normal = [tilt.sin(), 0.0, tilt.cos()];
    let xn = |x: usize| cam.pixel_ray(x as f64, 0.0).0;
    let plane: Vec<f32> = (0..w * h)
        .map(|i| {
            // Plane n·p = cos t through (0, 0, 1): z = cos t / (cos t + xn sin t).
            let denom = tilt.cos() + xn(i % w) * tilt.sin();
            if denom > 0.05 {
                (tilt.cos() / denom) as f32
            } else {
                0.0
            }
        })
        .collect();
    let (raw, _) = sense(
        &d,
        &cam,
        CleanImages {
            depth: &plane,
            instance: &ids,
            rgb: &rgb,
            object_of_instance: &[],
        },
        4,
    );
    let row = h / 2;
    let yn = cam.pixel_ray(0.0, row as f64).1;
    let (mut beyond, mut beyond_returned, mut inside, mut inside_returned) = (0, 0, 0, 0);
    for x in 1..w - 1 {
        let i = row * w + x;
        if plane[i] <= 0.0 || plane[i] as f64 > d.depth.max_range {
            continue;
        }
        let ray = [xn(x), yn, 1.0];
        let norm = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
        let angle = ((ray[0] * normal[0] + ray[2] * normal[2]) / norm)
            .abs()
            .acos()
            .to_degrees();
        if angle > d.depth.grazing_angle_deg + 1.0 {
            beyond += 1;
            beyond_returned += (raw[i] > 0) as usize;
        } else if angle < d.depth.grazing_angle_deg - 8.0 {
            inside += 1;
            inside_returned += (raw[i] > 0) as usize;
        }
    }
    assert!(
        beyond > 20 && inside > 20,
        "test plane covers both regimes ({beyond}, {inside})"
    );
    assert_eq!(beyond_returned, 0, "grazing pixels returned depth");
    assert!(
        inside_returned as f64 > 0.9 * inside as f64,
        "{inside_returned}/{inside} returned"
    );
}

#[test]
fn real_domain_differs_measurably_from_synthetic() {
    let cam = camera();
    let n = (cam.width * cam.height) as usize;
    // A scene-like clean image: two objects on a table with some texture.
    let depth: Vec<f32> = (0..n)
        .map(|i| {
            if (i % 640) > 200 && (i % 640) < 400 && i / 640 > 150 && i / 640 < 300 {
                0.45
            } else {
                0.55
            }
        })
        .collect();
    let ids: Vec<u16> = depth.iter().map(|&z| if z < 0.5 { 1 } else { 0 }).collect();
    let rgb: Vec<u8> = (0..n * 3).map(|i| ((i * 37) % 200 + 20) as u8).collect();
    let run = |d: &Domain| {
        sense(
            d,
            &cam,
            CleanImages {
                depth: &depth,
                instance: &ids,
                rgb: &rgb,
                object_of_instance: &[],
            },
            9,
        )
    };
    let (syn_d, syn_rgb) = run(&domain("synthetic"));
    let (real_d, real_rgb) = run(&domain("real"));
    let rgb_diff = |a: &[u8]| {
        a.iter()
            .zip(&rgb)
            .map(|(x, y)| (*x as f64 - *y as f64).abs())
            .sum::<f64>()
            / a.len() as f64
    };
    let (syn_err, real_err) = (rgb_diff(&syn_rgb), rgb_diff(&real_rgb));
    assert!(
        real_err > 3.0 * syn_err && real_err > 8.0,
        "RGB gap: synthetic {syn_err:.2}, real {real_err:.2} grey levels"
    );
    let missing = |d: &[u16]| d.iter().filter(|&&v| v == 0).count() as f64 / n as f64;
    assert!(
        missing(&real_d) > 2.0 * missing(&syn_d),
        "missing: synthetic {}, real {}",
        missing(&syn_d),
        missing(&real_d)
    );
    // Same seed, same bytes.
    assert_eq!(run(&domain("real")).1, real_rgb);
}

#[test]
fn bad_domain_values_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let text =
        std::fs::read_to_string(crate::common::repo().join("sim/domains/real.toml")).unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(
        &p,
        text.replace("random_dropout = 0.01", "random_dropout = 1.5"),
    )
    .unwrap();
    let e = Domain::load(&p).unwrap_err().to_string();
    assert!(
        e.ends_with("bad.toml: depth.random_dropout = 1.5: must be a probability in [0, 1]"),
        "{e}"
    );
}

/// The `real` domain's colour mismatch belongs to the object, as a real object's printed
/// colours do: the same object gets the same colours in whatever instance slot a scene gives
/// it, and two objects get different ones.
#[test]
fn the_colour_shift_follows_the_object_not_its_instance_slot() {
    let cam = camera();
    let n = (cam.width * cam.height) as usize;
    let mut d = domain("real");
    d.rgb.noise_sigma = 0.0;
    d.rgb.exposure = [1.0, 1.0];
    d.rgb.white_balance = [1.0, 1.0];
    assert!(d.rgb.texture_shift > 0.0);
    let depth = vec![0.6f32; n];
    // Instance 1 in the first half of the pixels, instance 2 in the second.
    let ids: Vec<u16> = (0..n).map(|i| if i < n / 2 { 1 } else { 2 }).collect();
    let rgb = vec![128u8; n * 3];
    let render = |lookup: &[u32]| {
        let (_, out) = sense(
            &d,
            &cam,
            CleanImages {
                depth: &depth,
                instance: &ids,
                rgb: &rgb,
                object_of_instance: lookup,
            },
            9,
        );
        let colour = |pixel: usize| [out[pixel * 3], out[pixel * 3 + 1], out[pixel * 3 + 2]];
        (colour(0), colour(n - 1))
    };
    let (first_5, second_7) = render(&object_of_instance([(1, 5), (2, 7)]));
    let (first_7, second_5) = render(&object_of_instance([(1, 7), (2, 5)]));
    assert_eq!(first_5, second_5, "object 5 in either slot");
    assert_eq!(first_7, second_7, "object 7 in either slot");
    assert_ne!(first_5, first_7, "two objects, two colour shifts");
}
