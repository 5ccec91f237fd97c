//! Colour of a visible surface point: perspective-correct attributes, per-pixel Lambert.
//!
//! Lighting is evaluated per pixel from the interpolated vertex normal and the surface point
//! rebuilt from the pixel ray and depth, so a large face lit by a nearby lamp shades smoothly
//! rather than with the per-vertex (Gouraud) approximation.

use super::camera::Projector;
use super::lighting::{Light, irradiance};
use super::material::Albedo;
use super::pipeline::Piece;
use super::raster::{Interpolator, Plane};
use super::transform::Rigid;
use crate::geometry::mesh::Mesh;

/// Attributes carried per vertex for colour: camera-frame normal (3) and the albedo's
/// interpolated value (3, see [`Albedo::vertex_value`]).
pub(crate) const ATTRS: usize = 6;

/// Appends the shading attributes of every vertex of `mesh` at pose `rigid` to `out`.
pub(crate) fn vertex_attributes(mesh: &Mesh, rigid: &Rigid, out: &mut Vec<[f32; ATTRS]>) {
    let albedo = Albedo::of(mesh);
    out.extend(mesh.normals.iter().enumerate().map(|(i, n)| {
        let n = rigid.rotate(n);
        let m = albedo.vertex_value(i);
        [n[0], n[1], n[2], m[0], m[1], m[2]]
    }));
}

/// What shading needs that is the same for every pixel of an instance.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Surface<'a> {
    pub albedo: Albedo<'a>,
    pub ambient: [f32; 3],
    pub lights: &'a [Light],
    pub projector: Projector,
}

/// Per-triangle shading setup.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TriangleShader {
    origin: [f32; 2],
    /// `b1/z` and `b2/z`: the barycentrics of vertices 1 and 2 over depth, affine in image
    /// space; times `z` they give perspective-correct barycentrics.
    b1_over_z: Plane,
    b2_over_z: Plane,
    a0: [f32; ATTRS],
    d1: [f32; ATTRS],
    d2: [f32; ATTRS],
    /// −1 when the triangle is seen from behind, so its normal faces the camera.
    normal_sign: f32,
}

impl TriangleShader {
    pub fn new(piece: &Piece<ATTRS>, interp: &Interpolator) -> Self {
        let [a0, a1, a2] = piece.attrs;
        let t = &piece.tri;
        Self {
            origin: interp.origin,
            b1_over_z: interp.plane([0.0, t[1].inv_z, 0.0]),
            b2_over_z: interp.plane([0.0, 0.0, t[2].inv_z]),
            a0,
            d1: std::array::from_fn(|k| a1[k] - a0[k]),
            d2: std::array::from_fn(|k| a2[k] - a0[k]),
            normal_sign: if piece.back { -1.0 } else { 1.0 },
        }
    }

    /// RGB8 of pixel `(x, y)` where the triangle is at depth `z`.
    #[inline]
    pub fn shade(&self, s: &Surface<'_>, x: u32, y: u32, z: f32) -> [u8; 3] {
        let (u, v) = (x as f32 + 0.5, y as f32 + 0.5);
        let (du, dv) = (u - self.origin[0], v - self.origin[1]);
        let b1 = self.b1_over_z.at(du, dv) * z;
        let b2 = self.b2_over_z.at(du, dv) * z;
        let a: [f32; ATTRS] =
            std::array::from_fn(|k| self.a0[k] + b1 * self.d1[k] + b2 * self.d2[k]);
        let len2 = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
        let scale = if len2 > 0.0 {
            self.normal_sign / len2.sqrt()
        } else {
            0.0
        };
        let n = [a[0] * scale, a[1] * scale, a[2] * scale];
        let e = irradiance(s.ambient, s.lights, s.projector.unproject(u, v, z), n);
        let albedo = s.albedo.at([a[3], a[4], a[5]]);
        // Saturating casts: negative or NaN light reads as black, overexposure as white.
        std::array::from_fn(|c| (albedo[c] * e[c] * 255.0 + 0.5) as u8)
    }
}
