//! Poses, rotations and meshes shared by every stage.
//!
//! Convention (see DESIGN.md): `T_a_b` maps coordinates in frame `b` into frame `a`; metres and
//! radians inside the program.

mod glam_convert;
pub mod mesh;
pub mod mesh_io;
pub mod mesh_ops;
mod pose;
pub mod primitives;
mod sampling;
mod support;

pub use glam_convert::{from_glam_pose, to_glam_pose};
pub use mesh::{Mesh, Texture};
pub use pose::{
    isometry_from_matrix_row_major, isometry_from_xyz_quat, isometry_from_xyz_rpy, look_at,
    matrix_row_major, nearest_rotation, pose_error, quat_wxyz,
};
pub use sampling::uniform_rotation;
pub use support::{Support, support_meshes};
