//! Surface colour (albedo): from the texture, else the vertex colours, else the base colour.

use crate::geometry::mesh::{Mesh, Texture};

/// Where an instance's albedo comes from, with the per-vertex quantity interpolated for it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Albedo<'a> {
    /// Sampled from the texture at the interpolated uv.
    Texture(&'a Texture, &'a [[f32; 2]]),
    /// Interpolated vertex colours.
    Vertex(&'a [[u8; 3]]),
    /// One colour for the whole mesh.
    Uniform([f32; 3]),
}

fn unit(c: [u8; 3]) -> [f32; 3] {
    c.map(|c| f32::from(c) / 255.0)
}

impl<'a> Albedo<'a> {
    pub fn of(mesh: &'a Mesh) -> Self {
        match (&mesh.texture, &mesh.uvs, &mesh.colors) {
            (Some(t), Some(uv), _) => Self::Texture(t, uv),
            (_, _, Some(c)) => Self::Vertex(c),
            _ => Self::Uniform(unit(mesh.base_color)),
        }
    }

    /// The quantity interpolated across triangles for vertex `i`: `(u, v, 0)` for a texture,
    /// the colour in `[0, 1]` for vertex colours, nothing for a uniform colour.
    #[inline]
    pub fn vertex_value(&self, i: usize) -> [f32; 3] {
        match self {
            Self::Texture(_, uv) => [uv[i][0], uv[i][1], 0.0],
            Self::Vertex(c) => unit(c[i]),
            Self::Uniform(_) => [0.0; 3],
        }
    }

    /// Albedo in `[0, 1]` given the interpolated [`Self::vertex_value`].
    #[inline]
    pub fn at(&self, value: [f32; 3]) -> [f32; 3] {
        match self {
            Self::Texture(t, _) => sample_bilinear(t, value[0], value[1]),
            Self::Vertex(_) => value,
            Self::Uniform(c) => *c,
        }
    }
}

/// Bilinear texture lookup with clamp-to-edge addressing (scanned and atlas textures do not
/// tile). `v = 1` is the top row, as the mesh's OBJ convention has it; texel `(i, j)` is
/// centred on `u = (i + 0.5) / width`, `v = 1 − (j + 0.5) / height`.
#[inline]
fn sample_bilinear(t: &Texture, u: f32, v: f32) -> [f32; 3] {
    let (w, h) = (t.width as usize, t.height as usize);
    // `max` first: it maps NaN to 0, so a degenerate uv reads a texel rather than garbage.
    let x = (u * w as f32 - 0.5).max(0.0).min((w - 1) as f32);
    let y = ((1.0 - v) * h as f32 - 0.5).max(0.0).min((h - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    // Byte offsets of the four neighbours; the right / lower ones clamp at the edge.
    let dx = if x0 + 1 < w { 3 } else { 0 };
    let dy = if y0 + 1 < h { 3 * w } else { 0 };
    let i00 = 3 * (y0 * w + x0);
    let (i10, i01) = (i00 + dx, i00 + dy);
    let i11 = i01 + dx;
    let rgb = &t.rgb[..];
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let texel = |i: usize| f32::from(rgb[i + c]);
        let top = texel(i00) + fx * (texel(i10) - texel(i00));
        let bottom = texel(i01) + fx * (texel(i11) - texel(i01));
        *o = (top + fy * (bottom - top)) * (1.0 / 255.0);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texture() -> Texture {
        // 2×2: top row red, green; bottom row blue, white.
        Texture {
            width: 2,
            height: 2,
            rgb: vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255],
        }
    }

    #[test]
    fn texel_centres_read_exact_colours_and_edges_clamp() {
        let t = texture();
        assert_eq!(sample_bilinear(&t, 0.25, 0.75), [1.0, 0.0, 0.0]);
        assert_eq!(sample_bilinear(&t, 0.75, 0.75), [0.0, 1.0, 0.0]);
        assert_eq!(sample_bilinear(&t, 0.25, 0.25), [0.0, 0.0, 1.0]);
        assert_eq!(sample_bilinear(&t, 0.0, 1.0), [1.0, 0.0, 0.0]);
        assert_eq!(sample_bilinear(&t, 7.0, -3.0), [1.0, 1.0, 1.0]);
        assert_eq!(sample_bilinear(&t, f32::NAN, f32::NAN), [1.0, 0.0, 0.0]);
        let mid = sample_bilinear(&t, 0.5, 0.75);
        assert!((mid[0] - 0.5).abs() < 1e-6 && (mid[1] - 0.5).abs() < 1e-6);
    }
}
