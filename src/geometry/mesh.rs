//! Triangle meshes as every stage uses them (renderer, physics, registration, export).

/// An RGB8 image used as a texture. Row 0 is the top of the image (texture v = 1).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes, row-major, RGB.
    pub rgb: Vec<u8>,
}

/// A triangle mesh in its own model frame, metres.
///
/// Attributes are per vertex; vertices on a texture seam are duplicated so that one index
/// addresses position, normal, uv and colour alike. Triangles are counter-clockwise seen
/// from outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions, m.
    pub positions: Vec<[f32; 3]>,
    /// Unit vertex normals (same length as `positions`).
    pub normals: Vec<[f32; 3]>,
    /// Texture coordinates (OBJ convention: v = 0 at the bottom of the image), if any.
    pub uvs: Option<Vec<[f32; 2]>>,
    /// Per-vertex colours, if any (e.g. LINEMOD PLYs).
    pub colors: Option<Vec<[u8; 3]>>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
    /// Texture image, if any (used with `uvs`).
    pub texture: Option<Texture>,
    /// Colour where there is neither texture nor vertex colour.
    pub base_color: [u8; 3],
}
