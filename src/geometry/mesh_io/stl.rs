//! STL, ASCII and binary, through `stl_io`. Vertices are shared where positions are identical
//! (as `stl_io` indexes them), and normals are computed from the triangles: STL's facet
//! normals describe faces, not vertices, and are often zero in files.

use std::io::Cursor;
use std::path::Path;

use super::{DEFAULT_GREY, MeshError, RawMesh};
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_ops::{MeshLimits, MeshProblem};

/// Size of a binary STL header (80 bytes of text + a u32 triangle count) and of one triangle.
const BINARY_HEADER: usize = 84;
const BINARY_TRIANGLE: usize = 50;

pub(super) fn read(path: &Path, limits: &MeshLimits) -> Result<RawMesh, MeshError> {
    let mut bytes = std::fs::read(path).map_err(|e| MeshError::read(path, e))?;
    let declared = (bytes.len() >= BINARY_HEADER)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as usize);
    let binary_size =
        declared.map(|n| BINARY_HEADER as u128 + (n as u128) * BINARY_TRIANGLE as u128);
    let starts_solid = bytes.starts_with(b"solid");
    if starts_solid && binary_size == Some(bytes.len() as u128) {
        // A binary file whose 80-byte free-text header begins with "solid" (several exporters
        // write one): stl_io would read it as ASCII. The header text means nothing, so blank it.
        bytes[..5].copy_from_slice(b"     ");
    } else if !starts_solid {
        let (Some(count), Some(size)) = (declared, binary_size) else {
            return Err(MeshError::parse(
                path,
                "STL",
                format!("{} bytes: too short for a binary STL header", bytes.len()),
            ));
        };
        if count > limits.max_triangles {
            return Err(MeshError::invalid(
                path,
                MeshProblem::TooLarge {
                    what: "triangle count in the header",
                    value: count.to_string(),
                    limit: limits.max_triangles.to_string(),
                },
            ));
        }
        if size > bytes.len() as u128 {
            return Err(MeshError::parse(
                path,
                "STL",
                format!(
                    "the header declares {count} triangles ({size} bytes) but the file has only {} bytes",
                    bytes.len()
                ),
            ));
        }
    }
    let indexed =
        stl_io::read_stl(&mut Cursor::new(bytes)).map_err(|e| MeshError::parse(path, "STL", e))?;
    if indexed.faces.len() > limits.max_triangles {
        return Err(MeshError::invalid(
            path,
            MeshProblem::TooLarge {
                what: "triangles",
                value: indexed.faces.len().to_string(),
                limit: limits.max_triangles.to_string(),
            },
        ));
    }
    let vertex_count = indexed.vertices.len();
    let mut triangles = Vec::with_capacity(indexed.faces.len());
    for (t, face) in indexed.faces.iter().enumerate() {
        if let Some(&index) = face
            .vertices
            .iter()
            .find(|&&i| i >= vertex_count || i > u32::MAX as usize)
        {
            return Err(MeshError::invalid(
                path,
                MeshProblem::IndexOutOfRange {
                    triangle: t,
                    index: index as i64,
                    vertex_count,
                },
            ));
        }
        triangles.push(face.vertices.map(|i| i as u32));
    }
    Ok(RawMesh {
        mesh: Mesh {
            positions: indexed.vertices.iter().map(|v| v.0).collect(),
            normals: Vec::new(),
            uvs: None,
            colors: None,
            triangles,
            texture: None,
            base_color: DEFAULT_GREY,
        },
        file_normals: false,
        warnings: Vec::new(),
    })
}
