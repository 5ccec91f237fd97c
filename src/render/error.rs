//! Why a render request was refused.
//!
//! Every input is checked before any buffer is touched, so a refused call leaves the previous
//! frame intact and never panics or draws garbage.

use std::fmt;

use super::Roi;

/// An invalid render request.
#[derive(Debug, Clone, PartialEq)]
pub enum RenderError {
    /// The image has zero width or height.
    ZeroSizeImage,
    /// The image is larger than [`super::MAX_IMAGE_SIZE`] on a side (the fixed-point
    /// rasteriser's range is sized for it).
    ImageTooLarge {
        /// Requested width, px.
        width: u32,
        /// Requested height, px.
        height: u32,
    },
    /// A focal length is not positive, or a focal length or principal-point coordinate is not
    /// finite or exceeds 10⁶ px.
    InvalidIntrinsics,
    /// The region of interest is empty or reaches outside the image.
    InvalidRoi(Roi),
    /// The near plane is not finite or is below [`super::MIN_NEAR_PLANE`].
    InvalidNearPlane(f64),
    /// An instance's pose has a NaN or infinite component.
    NonFinitePose {
        /// Index of the instance in the slice passed to the render call.
        instance: usize,
    },
    /// A vertex is not finite, in the model frame or once moved into the camera frame.
    NonFiniteVertex {
        /// Index of the instance.
        instance: usize,
        /// Index of the vertex in the instance's mesh.
        vertex: usize,
    },
    /// An instance uses id 0, which the id image reserves for background.
    ReservedId {
        /// Index of the instance.
        instance: usize,
    },
    /// A triangle refers to a vertex the mesh does not have.
    IndexOutOfRange {
        /// Index of the instance.
        instance: usize,
        /// Index of the triangle in the instance's mesh.
        triangle: usize,
    },
    /// A per-vertex attribute does not have one entry per position.
    AttributeLength {
        /// Index of the instance.
        instance: usize,
        /// Which attribute: `"normals"`, `"uvs"` or `"colors"`.
        attribute: &'static str,
        /// Number of positions.
        expected: usize,
        /// Number of entries found.
        found: usize,
    },
    /// The texture's byte count does not match its size, or the texture is empty.
    InvalidTexture {
        /// Index of the instance.
        instance: usize,
    },
    /// A lighting value (ambient, light position, colour or intensity) is not finite.
    NonFiniteLighting,
}

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroSizeImage => write!(f, "image has zero width or height"),
            Self::ImageTooLarge { width, height } => write!(
                f,
                "image {width}x{height} exceeds {} px on a side",
                super::MAX_IMAGE_SIZE
            ),
            Self::InvalidIntrinsics => write!(
                f,
                "intrinsics need focal lengths in (0, 1e6] px and a principal point within 1e6 px"
            ),
            Self::InvalidRoi(r) => write!(
                f,
                "region of interest [{}, {}) x [{}, {}) is empty or outside the image",
                r.x0, r.x1, r.y0, r.y1
            ),
            Self::InvalidNearPlane(near) => write!(
                f,
                "near plane {near} m must be finite and at least {} m",
                super::MIN_NEAR_PLANE
            ),
            Self::NonFinitePose { instance } => {
                write!(f, "instance {instance}: pose is not finite")
            }
            Self::NonFiniteVertex { instance, vertex } => {
                write!(f, "instance {instance}: vertex {vertex} is not finite")
            }
            Self::ReservedId { instance } => {
                write!(f, "instance {instance}: id 0 is reserved for background")
            }
            Self::IndexOutOfRange { instance, triangle } => write!(
                f,
                "instance {instance}: triangle {triangle} refers to a missing vertex"
            ),
            Self::AttributeLength {
                instance,
                attribute,
                expected,
                found,
            } => write!(
                f,
                "instance {instance}: {found} {attribute} for {expected} positions"
            ),
            Self::InvalidTexture { instance } => write!(
                f,
                "instance {instance}: texture is empty or its byte count does not match its size"
            ),
            Self::NonFiniteLighting => write!(f, "lighting has a non-finite value"),
        }
    }
}

impl std::error::Error for RenderError {}
