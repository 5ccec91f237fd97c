//! Region-of-interest renders equal the full render inside and leave background outside.

use physcell::render::{Instance, Lighting, PointLight, Renderer, Roi};

use super::common::{camera, scene_meshes, scene_poses};

#[test]
fn roi_renders_equal_the_full_render_inside_and_background_outside() {
    let k = camera();
    let meshes = scene_meshes();
    let poses = scene_poses();
    let scene: Vec<Instance<'_>> = meshes
        .iter()
        .zip(poses)
        .zip(1..)
        .map(|((m, p), id)| Instance::new(m, p, id))
        .collect();
    let lighting = Lighting {
        ambient: [0.3; 3],
        lights: vec![PointLight {
            position_camera: [0.3, -0.4, 0.0],
            color: [1.0; 3],
            intensity: 0.8,
        }],
    };
    let mut full = Renderer::new();
    full.render_rgb(&k, &scene, &lighting, None).unwrap();
    let mut r = Renderer::new();
    let rois = [
        Roi {
            x0: 150,
            y0: 180,
            x1: 270,
            y1: 300,
        },
        Roi {
            x0: 0,
            y0: 0,
            x1: 64,
            y1: 480,
        },
        Roi {
            x0: 300,
            y0: 200,
            x1: 640,
            y1: 480,
        },
        Roi {
            x0: 317,
            y0: 243,
            x1: 318,
            y1: 244,
        },
    ];
    for roi in rois {
        for rgb in [false, true] {
            // A full frame first, so that the ROI frame must clear what it left behind.
            r.render_depth(&k, &scene, None).unwrap();
            if rgb {
                r.render_rgb(&k, &scene, &lighting, Some(roi)).unwrap();
            } else {
                r.render_depth(&k, &scene, Some(roi)).unwrap();
            }
            for y in 0..k.height {
                for x in 0..k.width {
                    let i = (y * k.width + x) as usize;
                    let inside = x >= roi.x0 && x < roi.x1 && y >= roi.y0 && y < roi.y1;
                    let (d, id) = if inside {
                        (full.depth()[i], full.ids()[i])
                    } else {
                        (0.0, 0)
                    };
                    assert_eq!((r.depth()[i], r.ids()[i]), (d, id), "{roi:?} pixel {x},{y}");
                    if rgb {
                        let c = if inside {
                            &full.rgb().unwrap()[3 * i..3 * i + 3]
                        } else {
                            &[0; 3]
                        };
                        assert_eq!(
                            &r.rgb().unwrap()[3 * i..3 * i + 3],
                            c,
                            "{roi:?} pixel {x},{y}"
                        );
                    }
                }
            }
        }
    }
    // The first region holds part of the sphere, so the comparison saw real pixels.
    let roi = rois[0];
    let seen = (roi.y0..roi.y1).flat_map(|y| (roi.x0..roi.x1).map(move |x| (y * 640 + x) as usize));
    assert!(seen.filter(|&i| full.ids()[i] != 0).count() > 5000);
}
