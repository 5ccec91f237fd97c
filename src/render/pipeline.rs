//! From mesh triangles to rasteriser input: reject what misses the region of interest, cull
//! back faces, clip what crosses the near plane or leaves the guard band.

use super::camera::Projector;
use super::clip::{ClipVertex, clip_triangle};
use super::frustum::{CLIP, Frustum, REJECT};
use super::raster::{ScreenVertex, signed_area};
use super::transform::CamVertex;

/// A triangle ready to rasterise: positive signed area, with `N` attributes per corner.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Piece<const N: usize> {
    pub tri: [ScreenVertex; 3],
    pub attrs: [[f32; N]; 3],
    /// Drawn from behind (only when culling is off): the shader flips the normal.
    pub back: bool,
}

/// Assembles the triangles of one instance.
pub(crate) struct Assembler<'a> {
    /// The instance's vertices, in mesh order.
    pub vertices: &'a [CamVertex],
    pub frustum: &'a Frustum,
    pub projector: &'a Projector,
}

impl Assembler<'_> {
    /// Calls `draw` for each piece of mesh triangle `tri` to rasterise: none if it is
    /// rejected or culled, one if it needs no clipping, up to six after clipping. `attrs(i)`
    /// gives vertex `i`'s attributes; it is only called for triangles that are drawn.
    #[inline]
    pub fn triangle<const N: usize>(
        &self,
        tri: [u32; 3],
        cull: bool,
        attrs: &impl Fn(usize) -> [f32; N],
        draw: &mut impl FnMut(&Piece<N>),
    ) {
        let idx = tri.map(|i| i as usize);
        let v = idx.map(|i| &self.vertices[i]);
        if v[0].code & v[1].code & v[2].code & REJECT != 0 {
            return;
        }
        if (v[0].code | v[1].code | v[2].code) & CLIP == 0 {
            emit(v.map(|v| v.screen), || idx.map(attrs), cull, draw);
            return;
        }
        let clipped = clip_triangle(
            std::array::from_fn(|k| ClipVertex {
                p: v[k].p,
                attrs: attrs(idx[k]),
            }),
            self.frustum,
        );
        let c = clipped.corners();
        for i in 1..c.len().saturating_sub(1) {
            let fan = [c[0], c[i], c[i + 1]];
            let screen = fan.map(|v| ScreenVertex::new(self.projector.project(v.p)));
            emit(screen, || fan.map(|v| v.attrs), cull, draw);
        }
    }
}

/// Orients a projected triangle for the rasteriser, or drops it: back faces when culling,
/// zero-area ones always (they cover no pixel centre). The projection keeps orientation for
/// points in front of the camera, so a clipped piece faces the same way as its triangle.
#[inline]
fn emit<const N: usize>(
    tri: [ScreenVertex; 3],
    attrs: impl FnOnce() -> [[f32; N]; 3],
    cull: bool,
    draw: &mut impl FnMut(&Piece<N>),
) {
    let area = signed_area(&tri);
    if area > 0 {
        draw(&Piece {
            tri,
            attrs: attrs(),
            back: false,
        });
    } else if area < 0 && !cull {
        let a = attrs();
        draw(&Piece {
            tri: [tri[0], tri[2], tri[1]],
            attrs: [a[0], a[2], a[1]],
            back: true,
        });
    }
}
