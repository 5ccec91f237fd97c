//! Invalid inputs are refused with a typed error, and leave the previous frame untouched.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use physcell::config::CameraIntrinsics;
use physcell::render::{Instance, Lighting, PointLight, RenderError, Renderer, Roi};

use super::common::{camera, cuboid};

#[test]
fn invalid_requests_are_errors_not_panics() {
    let k = camera();
    let mesh = cuboid([0.05; 3], 1);
    let good = Instance::new(&mesh, Isometry3::translation(0.0, 0.0, 0.5), 1);
    let mut r = Renderer::new();
    r.render_depth(&k, &[good], None).unwrap();
    let before = r.depth().to_vec();

    let depth_err = |r: &mut Renderer, k: &CameraIntrinsics, inst: &[Instance<'_>], roi| {
        r.render_depth(k, inst, roi).unwrap_err()
    };
    assert_eq!(
        depth_err(&mut r, &CameraIntrinsics { width: 0, ..k }, &[good], None),
        RenderError::ZeroSizeImage
    );
    assert_eq!(
        depth_err(
            &mut r,
            &CameraIntrinsics { fx: f64::NAN, ..k },
            &[good],
            None
        ),
        RenderError::InvalidIntrinsics
    );
    let nan_t = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.5),
        UnitQuaternion::identity(),
    );
    assert_eq!(
        depth_err(
            &mut r,
            &k,
            &[
                good,
                Instance {
                    pose: nan_t,
                    ..good
                }
            ],
            None
        ),
        RenderError::NonFinitePose { instance: 1 }
    );
    let nan_q = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.5),
        UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
    );
    assert_eq!(
        depth_err(
            &mut r,
            &k,
            &[Instance {
                pose: nan_q,
                ..good
            }],
            None
        ),
        RenderError::NonFinitePose { instance: 0 }
    );
    assert_eq!(
        depth_err(&mut r, &k, &[Instance { id: 0, ..good }], None),
        RenderError::ReservedId { instance: 0 }
    );
    let bad_roi = Roi {
        x0: 10,
        y0: 10,
        x1: 700,
        y1: 20,
    };
    assert_eq!(
        depth_err(&mut r, &k, &[good], Some(bad_roi)),
        RenderError::InvalidRoi(bad_roi)
    );

    let mut broken = mesh.clone();
    broken.triangles[5][1] = 999;
    assert_eq!(
        depth_err(
            &mut r,
            &k,
            &[Instance {
                mesh: &broken,
                ..good
            }],
            None
        ),
        RenderError::IndexOutOfRange {
            instance: 0,
            triangle: 5
        }
    );
    let mut nan_vertex = mesh.clone();
    nan_vertex.positions[2][0] = f32::NAN;
    assert_eq!(
        depth_err(
            &mut r,
            &k,
            &[Instance {
                mesh: &nan_vertex,
                ..good
            }],
            None
        ),
        RenderError::NonFiniteVertex {
            instance: 0,
            vertex: 2
        }
    );

    let lit = Lighting {
        ambient: [1.0; 3],
        lights: vec![],
    };
    let mut short = mesh.clone();
    short.normals.pop();
    assert!(matches!(
        r.render_rgb(
            &k,
            &[Instance {
                mesh: &short,
                ..good
            }],
            &lit,
            None
        ),
        Err(RenderError::AttributeLength {
            attribute: "normals",
            ..
        })
    ));
    let mut bad_tex = mesh.clone();
    bad_tex.texture = Some(physcell::geometry::mesh::Texture {
        width: 4,
        height: 4,
        rgb: vec![0; 5],
    });
    assert_eq!(
        r.render_rgb(
            &k,
            &[Instance {
                mesh: &bad_tex,
                ..good
            }],
            &lit,
            None
        ),
        Err(RenderError::InvalidTexture { instance: 0 })
    );
    let dark = Lighting {
        ambient: [1.0; 3],
        lights: vec![PointLight {
            position_camera: [0.0; 3],
            color: [1.0; 3],
            intensity: f32::INFINITY,
        }],
    };
    assert_eq!(
        r.render_rgb(&k, &[good], &dark, None),
        Err(RenderError::NonFiniteLighting)
    );

    for near in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e-6] {
        assert!(
            matches!(
                r.set_near_plane(near),
                Err(RenderError::InvalidNearPlane(_))
            ),
            "{near}"
        );
    }
    assert_eq!(r.near_plane(), f64::from(0.01_f32));
    r.set_near_plane(0.05).unwrap();
    assert_eq!(r.near_plane(), f64::from(0.05_f32));

    // None of the refused calls touched the images.
    assert_eq!(r.depth(), before.as_slice());
    // Errors print as sentences.
    assert!(
        RenderError::NonFinitePose { instance: 2 }
            .to_string()
            .contains("instance 2")
    );
}
