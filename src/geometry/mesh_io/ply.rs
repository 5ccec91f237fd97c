//! PLY, ASCII and binary (little and big endian), read and written through `ply-rs-bw`.
//!
//! `ply-rs-bw` rather than `ply-rs` 0.1.3 (chosen by reading both, not by timing): it is the
//! maintained fork (edition 2024), returns a structured error with a line number for binary
//! payloads too, never reserves more than 65 536 elements up front whatever a header claims,
//! and drops `ply-rs`' build-time `skeptic` dependency tree. Header counts are still checked
//! here against the limits and the file size before any payload is read.
//!
//! Read: `vertex` with `x y z` (any numeric type), optional `nx ny nz`, `red green blue`
//! (`uchar` or float 0..1; `alpha` ignored) and texture coordinates (`texture_u texture_v`,
//! `s t` or `u v`); optional `face` with `vertex_indices` (or `vertex_index`), polygons split
//! into fans. No `face` element (or none with faces) is a point cloud. A BOP-style
//! `comment TextureFile name.png` with per-vertex texture coordinates loads the texture.
//!
//! Write: the BOP model layout (`x y z nx ny nz red green blue [texture_u texture_v]`, faces
//! as `list uchar int vertex_indices`).

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Header, Property, PropertyAccess, PropertyAccessResult,
    PropertyDef, PropertyType, ScalarType,
};
use ply_rs_bw::writer::Writer;

use super::texture::load_png;
use super::{DEFAULT_GREY, MeshError, RawMesh};
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_ops::{MeshLimits, MeshOps, MeshProblem, MeshRequirements};

/// Encoding of a written PLY file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyFormat {
    /// Text: readable, about three times larger.
    Ascii,
    /// Binary little endian: compact and fast; what most tools write.
    BinaryLittleEndian,
}

/// Texture coordinate property pairs, in order of preference.
const UV_NAMES: [[&str; 2]; 3] = [["texture_u", "texture_v"], ["s", "t"], ["u", "v"]];

/// One vertex as read (every slot a file may fill; the header says which it did).
#[derive(Default)]
struct PlyVertex {
    position: [f32; 3],
    normal: [f32; 3],
    color: [u8; 3],
    /// Indexed like [`UV_NAMES`].
    uv: [[f32; 2]; 3],
}

impl PlyVertex {
    fn float_slot(&mut self, name: &str) -> Option<&mut f32> {
        Some(match name {
            "x" => &mut self.position[0],
            "y" => &mut self.position[1],
            "z" => &mut self.position[2],
            "nx" => &mut self.normal[0],
            "ny" => &mut self.normal[1],
            "nz" => &mut self.normal[2],
            _ => {
                let (pair, k) = UV_NAMES
                    .iter()
                    .enumerate()
                    .find_map(|(p, names)| names.iter().position(|n| *n == name).map(|k| (p, k)))?;
                &mut self.uv[pair][k]
            }
        })
    }
}

impl PropertyAccess for PlyVertex {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        let channel = match name {
            "red" => Some(0),
            "green" => Some(1),
            "blue" => Some(2),
            _ => None,
        };
        if let Some(ch) = channel {
            return match property.to_u8_color_lossy() {
                Some(v) => {
                    self.color[ch] = v;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            };
        }
        match self.float_slot(name) {
            Some(slot) => match property.to_f32_lossy() {
                Some(v) => {
                    *slot = v;
                    PropertyAccessResult::Set
                }
                None => PropertyAccessResult::UnsupportedType,
            },
            None => PropertyAccessResult::Ignored,
        }
    }
}

/// One face as read: its vertex indices, the first three inline so that triangle meshes cost
/// no allocation per face.
#[derive(Default)]
struct PlyFace {
    first: [i64; 3],
    rest: Vec<i64>,
    count: usize,
}

impl PlyFace {
    fn index(&self, k: usize) -> i64 {
        if k < 3 {
            self.first[k]
        } else {
            self.rest[k - 3]
        }
    }

    fn fill(&mut self, values: impl Iterator<Item = i64>) {
        self.count = 0;
        self.rest.clear();
        for v in values {
            if self.count < 3 {
                self.first[self.count] = v;
            } else {
                self.rest.push(v);
            }
            self.count += 1;
        }
    }
}

impl PropertyAccess for PlyFace {
    fn new() -> Self {
        Self::default()
    }

    fn set_property(&mut self, name: &str, property: Property) -> PropertyAccessResult {
        if name != "vertex_indices" && name != "vertex_index" {
            return PropertyAccessResult::Ignored;
        }
        match property {
            Property::ListChar(v) => self.fill(v.into_iter().map(i64::from)),
            Property::ListUChar(v) => self.fill(v.into_iter().map(i64::from)),
            Property::ListShort(v) => self.fill(v.into_iter().map(i64::from)),
            Property::ListUShort(v) => self.fill(v.into_iter().map(i64::from)),
            Property::ListInt(v) => self.fill(v.into_iter().map(i64::from)),
            Property::ListUInt(v) => self.fill(v.into_iter().map(i64::from)),
            _ => return PropertyAccessResult::UnsupportedType,
        }
        PropertyAccessResult::Set
    }
}

/// An element we do not use: read (to get past it) and dropped. Zero-sized, so a list of them
/// allocates nothing.
struct Skipped;

impl PropertyAccess for Skipped {
    fn new() -> Self {
        Skipped
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// Rejects a header whose counts exceed the limits or could not fit in the file, before any
/// payload is read.
fn check_header(
    path: &Path,
    header: &Header,
    file_len: u64,
    limits: &MeshLimits,
) -> Result<(), MeshError> {
    for (name, element) in &header.elements {
        let (what, limit) = match name.as_str() {
            "vertex" => ("vertex count in the header", limits.max_vertices),
            "face" => ("face count in the header", limits.max_triangles),
            _ => (
                "element count in the header",
                limits.max_vertices.max(limits.max_triangles),
            ),
        };
        if element.count > limit {
            return Err(MeshError::invalid(
                path,
                MeshProblem::TooLarge {
                    what,
                    value: element.count.to_string(),
                    limit: limit.to_string(),
                },
            ));
        }
        // Smallest possible size of one element: ASCII needs at least a line break, binary at
        // least its scalars and list counts.
        let min_bytes: u64 = match header.encoding {
            Encoding::Ascii => 1,
            _ => element
                .properties
                .values()
                .map(|p| match &p.data_type {
                    PropertyType::Scalar(t) => scalar_size(t),
                    PropertyType::List(count_type, _) => scalar_size(count_type),
                })
                .sum(),
        };
        let needed = element.count as u128 * min_bytes as u128;
        if needed > file_len as u128 {
            return Err(MeshError::parse(
                path,
                "PLY",
                format!(
                    "the header declares {} {name} elements (at least {needed} bytes) but the \
                     file has only {file_len} bytes",
                    element.count
                ),
            ));
        }
    }
    Ok(())
}

pub(super) fn read(path: &Path, limits: &MeshLimits) -> Result<RawMesh, MeshError> {
    let file = File::open(path).map_err(|e| MeshError::read(path, e))?;
    let file_len = file.metadata().map_err(|e| MeshError::read(path, e))?.len();
    let mut reader = Reader::new(BufReader::new(file));
    let vertex_parser = Parser::<PlyVertex>::new();
    let parse_error = |e: ply_rs_bw::parser::ParseError| MeshError::parse(path, "PLY", e);
    let header = vertex_parser
        .read_header(&mut reader)
        .map_err(parse_error)?;
    check_header(path, &header, file_len, limits)?;

    let mut vertices: Vec<PlyVertex> = Vec::new();
    let mut faces: Vec<PlyFace> = Vec::new();
    let mut vertex_def: Option<&ElementDef> = None;
    for (name, element) in &header.elements {
        match name.as_str() {
            "vertex" => {
                vertex_def = Some(element);
                vertices = vertex_parser
                    .read_payload_for_element(&mut reader, element, &header)
                    .map_err(parse_error)?;
            }
            "face" => {
                faces = Parser::<PlyFace>::new()
                    .read_payload_for_element(&mut reader, element, &header)
                    .map_err(parse_error)?;
            }
            _ => {
                Parser::<Skipped>::new()
                    .read_payload_for_element(&mut reader, element, &header)
                    .map_err(parse_error)?;
            }
        }
    }
    let has = |names: &[&str]| {
        vertex_def.is_some_and(|def| names.iter().all(|n| def.properties.contains_key(*n)))
    };
    if let Some(missing) = ["x", "y", "z"]
        .iter()
        .find(|n| vertex_def.is_some() && !has(&[n]))
    {
        return Err(MeshError::parse(
            path,
            "PLY",
            format!("the vertex element has no {missing} property"),
        ));
    }
    let vertex_count = vertices.len();
    let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(faces.len());
    for (f, face) in faces.iter().enumerate() {
        if face.count < 3 {
            return Err(MeshError::parse(
                path,
                "PLY",
                format!(
                    "face {f} has {} vertex indices (a face needs at least 3)",
                    face.count
                ),
            ));
        }
        let checked = |k: usize, triangle: usize| -> Result<u32, MeshError> {
            let index = face.index(k);
            if index < 0 || index as u64 >= vertex_count as u64 {
                Err(MeshError::invalid(
                    path,
                    MeshProblem::IndexOutOfRange {
                        triangle,
                        index,
                        vertex_count,
                    },
                ))
            } else {
                Ok(index as u32)
            }
        };
        for k in 1..face.count - 1 {
            if triangles.len() >= limits.max_triangles {
                return Err(MeshError::invalid(
                    path,
                    MeshProblem::TooLarge {
                        what: "triangles",
                        value: format!("more than {}", limits.max_triangles),
                        limit: limits.max_triangles.to_string(),
                    },
                ));
            }
            let t = triangles.len();
            triangles.push([checked(0, t)?, checked(k, t)?, checked(k + 1, t)?]);
        }
    }

    let file_normals = has(&["nx", "ny", "nz"]);
    let uv_pair = UV_NAMES.iter().position(|names| has(names));
    let mut warnings = Vec::new();
    let mut mesh = Mesh {
        positions: vertices.iter().map(|v| v.position).collect(),
        normals: if file_normals {
            vertices.iter().map(|v| v.normal).collect()
        } else {
            Vec::new()
        },
        uvs: uv_pair.map(|p| vertices.iter().map(|v| v.uv[p]).collect()),
        colors: has(&["red", "green", "blue"]).then(|| vertices.iter().map(|v| v.color).collect()),
        triangles,
        texture: None,
        base_color: DEFAULT_GREY,
    };
    let texture_file = header
        .comments
        .iter()
        .find_map(|c| c.trim().strip_prefix("TextureFile").map(str::trim))
        .filter(|name| !name.is_empty());
    if let Some(name) = texture_file {
        let file = path.parent().unwrap_or(Path::new("")).join(name);
        if mesh.uvs.is_none() {
            warnings.push(format!(
                "{}: names texture {} but has no per-vertex texture coordinates; texture ignored",
                path.display(),
                file.display()
            ));
        } else {
            match load_png(&file, limits.max_texture_side) {
                Ok(t) => mesh.texture = Some(t),
                Err(e) => warnings.push(format!(
                    "{}: texture {} {e}; using {}",
                    path.display(),
                    file.display(),
                    if mesh.colors.is_some() {
                        "the vertex colours"
                    } else {
                        "flat grey"
                    }
                )),
            }
        }
    }
    Ok(RawMesh {
        mesh,
        file_normals,
        warnings,
    })
}

/// A vertex as written.
#[derive(Default)]
struct OutVertex {
    position: [f32; 3],
    normal: [f32; 3],
    color: [u8; 3],
    uv: [f32; 2],
}

impl PropertyAccess for OutVertex {
    fn new() -> Self {
        Self::default()
    }

    fn get_float(&self, name: &str) -> Option<f32> {
        Some(match name {
            "x" => self.position[0],
            "y" => self.position[1],
            "z" => self.position[2],
            "nx" => self.normal[0],
            "ny" => self.normal[1],
            "nz" => self.normal[2],
            "texture_u" => self.uv[0],
            "texture_v" => self.uv[1],
            _ => return None,
        })
    }

    fn get_uchar(&self, name: &str) -> Option<u8> {
        match name {
            "red" => Some(self.color[0]),
            "green" => Some(self.color[1]),
            "blue" => Some(self.color[2]),
            _ => None,
        }
    }
}

/// A triangle as written.
#[derive(Default)]
struct OutFace([i32; 3]);

impl PropertyAccess for OutFace {
    fn new() -> Self {
        Self::default()
    }

    fn get_list_int(&self, name: &str) -> Option<&[i32]> {
        (name == "vertex_indices").then_some(&self.0[..])
    }
}

/// Writes `mesh` as PLY with positions multiplied by `scale` (1000 for BOP's millimetres),
/// unit normals, a colour per vertex ([`MeshOps::vertex_color`]: the texture at the vertex's
/// uv, else its vertex colour, else the base colour), `texture_u texture_v` when the mesh has
/// uvs, and its triangles. Written atomically (temporary file, then rename).
pub fn write_ply(path: &Path, mesh: &Mesh, format: PlyFormat, scale: f32) -> Result<(), MeshError> {
    write_ply_textured(path, mesh, format, scale, None)
}

/// [`write_ply`], adding BOP's `comment TextureFile <name>` so that readers find the texture
/// image written beside it.
pub(crate) fn write_ply_textured(
    path: &Path,
    mesh: &Mesh,
    format: PlyFormat,
    scale: f32,
    texture_file: Option<&str>,
) -> Result<(), MeshError> {
    let write_error = |source| MeshError::Write {
        path: path.to_path_buf(),
        source,
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(MeshError::BadScale {
            path: path.to_path_buf(),
            scale,
        });
    }
    mesh.validate(&MeshRequirements::points())
        .map_err(|problem| MeshError::invalid(path, problem))?;
    if mesh.triangles.len() > i32::MAX as usize || mesh.positions.len() > i32::MAX as usize {
        return Err(MeshError::invalid(
            path,
            MeshProblem::TooLarge {
                what: "vertices for a PLY int index",
                value: mesh.positions.len().to_string(),
                limit: i32::MAX.to_string(),
            },
        ));
    }

    let mut header = Header::new();
    header.encoding = match format {
        PlyFormat::Ascii => Encoding::Ascii,
        PlyFormat::BinaryLittleEndian => Encoding::BinaryLittleEndian,
    };
    if let Some(name) = texture_file {
        header.comments.push(format!("TextureFile {name}"));
    }
    let float = || PropertyType::Scalar(ScalarType::Float);
    let mut vertex = ElementDef::new("vertex".to_string());
    vertex.count = mesh.positions.len();
    let mut names = vec!["x", "y", "z", "nx", "ny", "nz"];
    if mesh.uvs.is_some() {
        names.extend(["texture_u", "texture_v"]);
    }
    for name in &names[..6] {
        vertex
            .properties
            .add(PropertyDef::new(name.to_string(), float()));
    }
    for name in ["red", "green", "blue"] {
        vertex.properties.add(PropertyDef::new(
            name.to_string(),
            PropertyType::Scalar(ScalarType::UChar),
        ));
    }
    for name in &names[6..] {
        vertex
            .properties
            .add(PropertyDef::new(name.to_string(), float()));
    }
    let mut face = ElementDef::new("face".to_string());
    face.count = mesh.triangles.len();
    face.properties.add(PropertyDef::new(
        "vertex_indices".to_string(),
        PropertyType::List(ScalarType::UChar, ScalarType::Int),
    ));
    header.elements.add(vertex);
    header.elements.add(face);

    let vertices: Vec<OutVertex> = (0..mesh.positions.len())
        .map(|i| OutVertex {
            position: mesh.positions[i].map(|v| v * scale),
            normal: mesh.normals[i],
            color: mesh.vertex_color(i).unwrap_or(mesh.base_color),
            uv: mesh.uvs.as_ref().map_or([0.0; 2], |uv| uv[i]),
        })
        .collect();
    let faces: Vec<OutFace> = mesh
        .triangles
        .iter()
        .map(|t| OutFace(t.map(|i| i as i32)))
        .collect();
    super::write_atomically(path, |out: &mut dyn Write| {
        let mut out = out;
        Writer::<OutVertex>::new().write_header(&mut out, &header)?;
        Writer::<OutVertex>::new().write_payload_of_element(
            &mut out,
            &vertices,
            &header.elements["vertex"],
            &header,
        )?;
        Writer::<OutFace>::new().write_payload_of_element(
            &mut out,
            &faces,
            &header.elements["face"],
            &header,
        )?;
        Ok(())
    })
    .map_err(write_error)
}
