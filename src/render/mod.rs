//! CPU rendering of known objects as the wrist camera would see them: metric depth, instance
//! ids and shaded colour. The pose search renders thousands of hypotheses per scene, so this
//! is built for throughput on one core: per-vertex transforms, integer edge functions on a
//! 1/256 px grid, incremental stepping, outcode rejection and dirty-region clearing.
//!
//! Conventions:
//! - Cameras are [`CameraIntrinsics`](crate::config::CameraIntrinsics), with the
//!   calibration's convention: optical frame x right, y down, z forward; pixel `(i, j)` has its
//!   centre at `(i, j)` (the `camera` module says how the rasteriser works half a pixel over).
//!   Lens distortion is not applied: the renderer draws rectified images.
//! - Depth is the camera-frame z of the surface, m, from interpolated `1/z` (exact for planar
//!   triangles); 0 means no surface. Ids are [`Instance::id`], 0 for background.
//! - Mesh triangles are counter-clockwise seen from outside; back faces are culled per
//!   instance ([`Instance::cull_back_faces`]). Triangles crossing the near plane are clipped
//!   in camera space, never dropped.
//! - Coverage uses the top-left fill rule: triangles sharing an edge neither overlap nor
//!   leave cracks.
//! - Images are row-major with row 0 at the top, in buffers the [`Renderer`] reuses.

mod camera;
mod clip;
mod error;
mod frame;
mod frustum;
mod instance;
mod lighting;
mod material;
mod pipeline;
mod raster;
mod renderer;
mod roi;
mod shading;
mod transform;

pub use camera::{PixelExtent, projected_extent, validate_intrinsics};
pub use error::RenderError;
pub use instance::{Instance, SUPPORT_INSTANCE};
pub use lighting::{Lighting, PointLight};
pub use renderer::{DEFAULT_NEAR_PLANE, Renderer};
pub use roi::Roi;

/// Largest image side the renderer accepts, px (bounds its fixed-point range).
pub const MAX_IMAGE_SIZE: u32 = 8192;

/// Smallest near plane the renderer accepts, m: closer, inverse depths grow large enough to
/// cost precision in the interpolation.
pub const MIN_NEAR_PLANE: f64 = 1e-4;
