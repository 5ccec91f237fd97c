//! Simple closed meshes for supports and tests.

use super::mesh::Mesh;

/// A closed box of full size `size` centred at the origin, one flat colour, outward CCW
/// triangles, 4 vertices per face (so normals are per face).
pub fn box_mesh(size: [f64; 3], color: [u8; 3]) -> Mesh {
    let h = size.map(|s| (s / 2.0) as f32);
    let mut positions = Vec::with_capacity(24);
    let mut normals = Vec::with_capacity(24);
    let mut triangles = Vec::with_capacity(12);
    // For each axis and sign: the face's normal axis, and two in-plane axes (u × v = n).
    for axis in 0..3 {
        for sign in [1.0f32, -1.0] {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = positions.len() as u32;
            for (su, sv) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = [0.0f32; 3];
                p[axis] = sign * h[axis];
                p[u] = su * h[u];
                p[v] = sign * sv * h[v];
                positions.push(p);
                let mut n = [0.0f32; 3];
                n[axis] = sign;
                normals.push(n);
            }
            triangles.push([base, base + 1, base + 2]);
            triangles.push([base, base + 2, base + 3]);
        }
    }
    Mesh {
        positions,
        normals,
        uvs: None,
        colors: None,
        triangles,
        texture: None,
        base_color: color,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn box_is_closed_and_outward() {
        let m = box_mesh([0.2, 0.1, 0.05], [1, 2, 3]);
        assert_eq!(m.triangles.len(), 12);
        // Signed volume from the divergence theorem equals the box volume (outward winding).
        let v: f64 = m
            .triangles
            .iter()
            .map(|t| {
                let p = |i: u32| Vector3::from(m.positions[i as usize].map(|c| c as f64));
                p(t[0]).dot(&p(t[1]).cross(&p(t[2]))) / 6.0
            })
            .sum();
        assert!((v - 0.2 * 0.1 * 0.05).abs() < 1e-9, "{v}");
        // Each triangle's geometric normal agrees with its vertex normals.
        for t in &m.triangles {
            let p = |i: u32| Vector3::from(m.positions[i as usize].map(|c| c as f64));
            let n = (p(t[1]) - p(t[0])).cross(&(p(t[2]) - p(t[0])));
            assert!(n.dot(&Vector3::from(m.normals[t[0] as usize].map(|c| c as f64))) > 0.0);
        }
    }
}
