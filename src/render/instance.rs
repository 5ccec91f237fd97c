//! What to draw: a mesh at a pose, tagged with the id the instance image reports.

use nalgebra::Isometry3;

use super::RenderError;
use crate::geometry::mesh::Mesh;

/// Instance id the renderer gets for supports (table, bin, shelf). Object instances use
/// 1..SUPPORT_INSTANCE; labels treat this id as background.
pub const SUPPORT_INSTANCE: u16 = u16::MAX;

/// One object to render.
#[derive(Debug, Clone, Copy)]
pub struct Instance<'a> {
    /// The object's mesh, in its model frame.
    pub mesh: &'a Mesh,
    /// `T_camera_object`: maps model-frame points into the camera's optical frame.
    pub pose: Isometry3<f64>,
    /// Value written to the id image where this instance is visible; 0 is background and
    /// refused.
    pub id: u16,
    /// Skip triangles seen from behind. Right for closed meshes (their back faces are always
    /// hidden, so culling halves the work without changing the image); turn it off for open
    /// surfaces such as a table top or a bin wall seen from either side.
    pub cull_back_faces: bool,
}

impl<'a> Instance<'a> {
    /// An instance of a closed mesh (back faces culled).
    #[must_use]
    pub fn new(mesh: &'a Mesh, pose: Isometry3<f64>, id: u16) -> Self {
        Self {
            mesh,
            pose,
            id,
            cull_back_faces: true,
        }
    }

    /// Checks what a depth render needs: id, pose and triangle indices (`index` is this
    /// instance's position in the call, for the error).
    pub(crate) fn validate_geometry(&self, index: usize) -> Result<(), RenderError> {
        if self.id == 0 {
            return Err(RenderError::ReservedId { instance: index });
        }
        let q = self.pose.rotation.coords;
        let t = self.pose.translation.vector;
        if !q.iter().chain(t.iter()).all(|c| c.is_finite()) {
            return Err(RenderError::NonFinitePose { instance: index });
        }
        let n = self.mesh.positions.len();
        // One branch-free pass (it vectorises), and a search only on failure.
        let mut max = 0;
        for t in &self.mesh.triangles {
            max = max.max(t[0]).max(t[1]).max(t[2]);
        }
        if !self.mesh.triangles.is_empty() && max as usize >= n {
            let triangle = self
                .mesh
                .triangles
                .iter()
                .position(|t| t.iter().any(|&i| i as usize >= n))
                .unwrap_or_default();
            return Err(RenderError::IndexOutOfRange {
                instance: index,
                triangle,
            });
        }
        Ok(())
    }

    /// Checks what colour rendering needs on top: attribute lengths and texture size.
    pub(crate) fn validate_appearance(&self, index: usize) -> Result<(), RenderError> {
        let m = self.mesh;
        let n = m.positions.len();
        let check = |attribute: &'static str, found: usize| {
            if found == n {
                Ok(())
            } else {
                Err(RenderError::AttributeLength {
                    instance: index,
                    attribute,
                    expected: n,
                    found,
                })
            }
        };
        check("normals", m.normals.len())?;
        if let Some(uvs) = &m.uvs {
            check("uvs", uvs.len())?;
        }
        if let Some(colors) = &m.colors {
            check("colors", colors.len())?;
        }
        if let Some(t) = &m.texture {
            let bytes = t.width as usize * t.height as usize * 3;
            if t.width == 0 || t.height == 0 || t.rgb.len() != bytes {
                return Err(RenderError::InvalidTexture { instance: index });
            }
        }
        Ok(())
    }
}
