//! Wavefront OBJ with MTL materials and PNG diffuse textures (`map_Kd`), through `tobj`
//! (single-index, triangulated: one index addresses position, uv and normal alike).
//!
//! Sub-meshes (objects, groups, material changes) are merged into one [`Mesh`]. Colour, in
//! order of preference: the material's texture; the material's `Kd` as a flat colour where the
//! texture is missing or undecodable (a warning, not an error: the shape is still right);
//! per-vertex colours (`v x y z r g b`) only when no sub-mesh has a material, because exporters
//! such as MeshLab write a default vertex colour next to the material that carries the real
//! appearance. Several textures are packed into one atlas, with flat-coloured sub-meshes
//! pointing at a small tile of their colour.

use std::cell::RefCell;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use super::texture::{TextureError, Tile, build_atlas, load_png};
use super::{DEFAULT_GREY, MeshError, RawMesh, unit_color_to_u8};
use crate::geometry::mesh::{Mesh, Texture};
use crate::geometry::mesh_ops::{MeshLimits, MeshProblem};

/// Where a sub-mesh's colour comes from.
#[derive(Clone, Copy, PartialEq)]
enum Source {
    /// Texture number `texture` (into the loaded textures); `kd` is its material's flat colour.
    Texture {
        texture: usize,
        kd: [u8; 3],
    },
    Flat([u8; 3]),
}

pub(super) fn read(path: &Path, limits: &MeshLimits) -> Result<RawMesh, MeshError> {
    let file = File::open(path).map_err(|e| MeshError::read(path, e))?;
    let obj_dir = path.parent().unwrap_or(Path::new(""));
    let mtl_files: RefCell<Vec<PathBuf>> = RefCell::new(Vec::new());
    let warnings: RefCell<Vec<String>> = RefCell::new(Vec::new());
    let options = tobj::LoadOptions {
        single_index: true,
        triangulate: true,
        ignore_points: true,
        ignore_lines: true,
    };
    let (models, materials) = tobj::load_obj_buf(&mut BufReader::new(file), &options, |mtl| {
        let full = obj_dir.join(mtl);
        let result = match std::fs::read(&full) {
            Ok(bytes) => {
                let (text, fixes) = normalize_mtl_colors(&bytes);
                warnings.borrow_mut().extend(
                    fixes
                        .into_iter()
                        .map(|fix| format!("{}: {}", full.display(), fix)),
                );
                tobj::load_mtl_buf(&mut std::io::Cursor::new(text)).map_err(|e| e.to_string())
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err("not found".to_string()),
            Err(e) => Err(e.to_string()),
        };
        let result = result.map_err(|why| {
            warnings.borrow_mut().push(format!(
                "{}: material library {}: {why}; its materials are treated as default grey",
                path.display(),
                full.display()
            ));
            tobj::LoadError::OpenFileFailed
        });
        mtl_files.borrow_mut().push(full);
        result
    })
    .map_err(|e| MeshError::parse(path, "OBJ", e))?;
    let mut warnings = warnings.into_inner();
    // tobj reports a failed library again here; it has been warned about above.
    let materials = materials.unwrap_or_default();
    let texture_dir = mtl_files
        .borrow()
        .first()
        .and_then(|m| m.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| obj_dir.to_path_buf());

    // Resolve each used material's colour source, loading each texture file once.
    let mut textures: Vec<Texture> = Vec::new();
    let mut texture_by_path: HashMap<PathBuf, Option<usize>> = HashMap::new();
    let mut material_source: HashMap<usize, Source> = HashMap::new();
    for model in &models {
        let Some(id) = model.mesh.material_id else {
            continue;
        };
        if material_source.contains_key(&id) {
            continue;
        }
        let Some(material) = materials.get(id) else {
            continue;
        };
        let kd = material.diffuse.map(unit_color_to_u8);
        let flat = kd.unwrap_or(DEFAULT_GREY);
        let source = match material.diffuse_texture.as_deref().map(str::trim) {
            Some(name) if !name.is_empty() => {
                let file = texture_dir.join(texture_file_name(name));
                let loaded =
                    *texture_by_path.entry(file.clone()).or_insert_with(|| {
                        match load_png(&file, limits.max_texture_side) {
                            Ok(t) => {
                                textures.push(t);
                                Some(textures.len() - 1)
                            }
                            Err(e) => {
                                let what = match e {
                                    TextureError::NotFound => "not found".to_string(),
                                    other => other.to_string(),
                                };
                                let from = if kd.is_some() {
                                    "from Kd"
                                } else {
                                    "(the default; the material has no Kd)"
                                };
                                warnings.push(format!(
                                    "{}: texture {} {what}; using flat colour ({},{},{}) {from}",
                                    path.display(),
                                    file.display(),
                                    flat[0],
                                    flat[1],
                                    flat[2]
                                ));
                                None
                            }
                        }
                    });
                match loaded {
                    Some(texture) => Source::Texture { texture, kd: flat },
                    None => Source::Flat(flat),
                }
            }
            _ => Source::Flat(flat),
        };
        material_source.insert(id, source);
    }

    // Merge the sub-meshes.
    let any_material = models.iter().any(|m| m.mesh.material_id.is_some());
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut normals: Vec<[f32; 3]> = Vec::new();
    let mut file_uvs: Vec<Option<[f32; 2]>> = Vec::new();
    let mut vertex_colors: Vec<Option<[u8; 3]>> = Vec::new();
    let mut vertex_source: Vec<Source> = Vec::new();
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    let mut any_normals = false;
    for model in &models {
        let m = &model.mesh;
        let n = m.positions.len() / 3;
        if m.positions.len() % 3 != 0 || m.indices.len() % 3 != 0 {
            return Err(MeshError::parse(
                path,
                "OBJ",
                format!("sub-mesh {:?} is inconsistent after parsing", model.name),
            ));
        }
        if positions.len() + n > limits.max_vertices {
            return Err(MeshError::invalid(
                path,
                MeshProblem::TooLarge {
                    what: "vertices",
                    value: format!("more than {}", limits.max_vertices),
                    limit: limits.max_vertices.to_string(),
                },
            ));
        }
        let has_uv = m.texcoords.len() == 2 * n && n > 0;
        let has_normals = m.normals.len() == 3 * n && n > 0;
        let has_colors = m.vertex_color.len() == 3 * n && n > 0;
        any_normals |= has_normals;
        let mut source = match m.material_id {
            Some(id) => material_source
                .get(&id)
                .copied()
                .unwrap_or(Source::Flat(DEFAULT_GREY)),
            None => Source::Flat(DEFAULT_GREY),
        };
        if let (Source::Texture { kd, .. }, false) = (source, has_uv) {
            warnings.push(format!(
                "{}: sub-mesh {:?} has a textured material but no texture coordinates; using \
                 flat colour ({},{},{}) from Kd",
                path.display(),
                model.name,
                kd[0],
                kd[1],
                kd[2]
            ));
            source = Source::Flat(kd);
        }
        let offset = positions.len() as u32;
        for i in 0..n {
            positions.push([
                m.positions[3 * i],
                m.positions[3 * i + 1],
                m.positions[3 * i + 2],
            ]);
            normals.push(if has_normals {
                [m.normals[3 * i], m.normals[3 * i + 1], m.normals[3 * i + 2]]
            } else {
                [0.0; 3]
            });
            file_uvs.push(has_uv.then(|| [m.texcoords[2 * i], m.texcoords[2 * i + 1]]));
            vertex_colors.push(has_colors.then(|| {
                unit_color_to_u8([
                    m.vertex_color[3 * i],
                    m.vertex_color[3 * i + 1],
                    m.vertex_color[3 * i + 2],
                ])
            }));
            vertex_source.push(source);
        }
        for t in m.indices.chunks_exact(3) {
            let tri = [t[0], t[1], t[2]];
            if let Some(&bad) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::invalid(
                    path,
                    MeshProblem::IndexOutOfRange {
                        triangle: triangles.len(),
                        index: bad as i64,
                        vertex_count: n,
                    },
                ));
            }
            triangles.push(tri.map(|i| i + offset));
        }
    }

    let mut mesh = Mesh {
        positions,
        normals: if any_normals { normals } else { Vec::new() },
        uvs: None,
        colors: None,
        triangles,
        texture: None,
        base_color: DEFAULT_GREY,
    };
    let used_textures: Vec<usize> = {
        let mut t: Vec<usize> = vertex_source
            .iter()
            .filter_map(|s| match s {
                Source::Texture { texture, .. } => Some(*texture),
                Source::Flat(_) => None,
            })
            .collect();
        t.sort_unstable();
        t.dedup();
        t
    };
    let all_uv: Option<Vec<[f32; 2]>> = file_uvs.iter().copied().collect();
    if used_textures.is_empty() {
        let flats: Vec<[u8; 3]> = vertex_source
            .iter()
            .map(|s| match s {
                Source::Flat(c) | Source::Texture { kd: c, .. } => *c,
            })
            .collect();
        let vertex_rgb: Option<Vec<[u8; 3]>> = vertex_colors.iter().copied().collect();
        match (any_material, vertex_rgb) {
            (false, Some(rgb)) if !rgb.is_empty() => mesh.colors = Some(rgb),
            _ => {
                mesh.base_color = flats.first().copied().unwrap_or(DEFAULT_GREY);
                if flats.iter().any(|c| *c != mesh.base_color) {
                    mesh.colors = Some(flats);
                }
            }
        }
        mesh.uvs = all_uv;
    } else {
        let kd_first = vertex_source.iter().find_map(|s| match s {
            Source::Texture { kd, .. } => Some(*kd),
            Source::Flat(_) => None,
        });
        mesh.base_color = kd_first.unwrap_or(DEFAULT_GREY);
        let single = used_textures.len() == 1
            && vertex_source
                .iter()
                .all(|s| matches!(s, Source::Texture { .. }));
        if let (true, Some(uvs)) = (single, all_uv) {
            mesh.uvs = Some(uvs);
            mesh.texture = Some(textures.swap_remove(used_textures[0]));
        } else {
            let mut flats: Vec<[u8; 3]> = vertex_source
                .iter()
                .filter_map(|s| match s {
                    Source::Flat(c) => Some(*c),
                    Source::Texture { .. } => None,
                })
                .collect();
            flats.sort_unstable();
            flats.dedup();
            let tiles: Vec<Tile> = used_textures
                .iter()
                .map(|&t| Tile::Image(&textures[t]))
                .chain(flats.iter().map(|&c| Tile::Flat(c)))
                .collect();
            let Some((atlas, placements)) = build_atlas(&tiles, limits.max_texture_side) else {
                return Err(MeshError::invalid(
                    path,
                    MeshProblem::TooLarge {
                        what: "texture atlas side (px)",
                        value: format!("more than {}", limits.max_texture_side),
                        limit: limits.max_texture_side.to_string(),
                    },
                ));
            };
            let mut wrapped = false;
            let uvs = vertex_source
                .iter()
                .zip(&file_uvs)
                .map(|(s, uv)| match s {
                    Source::Texture { texture, .. } => {
                        let tile = used_textures.iter().position(|t| t == texture).unwrap_or(0);
                        let uv = uv.unwrap_or([0.5, 0.5]);
                        wrapped |= uv.iter().any(|t| !(0.0..=1.0).contains(t));
                        placements[tile].map(uv)
                    }
                    Source::Flat(c) => {
                        let tile =
                            used_textures.len() + flats.iter().position(|f| f == c).unwrap_or(0);
                        placements[tile].map([0.5, 0.5])
                    }
                })
                .collect();
            if wrapped {
                warnings.push(format!(
                    "{}: texture coordinates outside [0, 1] were wrapped per vertex to pack \
                     several textures into one; triangles that cross a repeat may look wrong",
                    path.display()
                ));
            }
            mesh.uvs = Some(uvs);
            mesh.texture = Some(atlas);
        }
    }
    Ok(RawMesh {
        file_normals: any_normals,
        mesh,
        warnings,
    })
}

/// The file name in a `map_Kd` statement, which may carry options before it
/// (`map_Kd -s 1 1 1 tex.png`): options start with `-`, so then the file is the last word.
fn texture_file_name(statement: &str) -> &str {
    if statement.starts_with('-') {
        statement.split_whitespace().last().unwrap_or(statement)
    } else {
        statement
    }
}

/// Rewrites MTL colour statements (`Ka`, `Kd`, `Ks`, `Ke`) that `tobj` 4.0.5 would panic on
/// (its `parse_float3` unwraps when fewer than three numbers follow): one number means grey
/// (`g = b = r`, as the MTL specification says); none or two numbers cannot be read and the
/// statement is dropped. Returns the text and a note for each statement changed.
fn normalize_mtl_colors(bytes: &[u8]) -> (Vec<u8>, Vec<String>) {
    let mut out = Vec::with_capacity(bytes.len() + 16);
    let mut notes = Vec::new();
    for (n, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let text = String::from_utf8_lossy(line);
        let mut words = text.split_whitespace();
        let keyword = words.next();
        if let Some(k @ ("Ka" | "Kd" | "Ks" | "Ke")) = keyword {
            let values: Vec<&str> = words.collect();
            let numeric = values.iter().all(|v| v.parse::<f32>().is_ok());
            if numeric && values.len() < 3 {
                if let [grey] = values[..] {
                    out.extend_from_slice(format!("{k} {grey} {grey} {grey}").as_bytes());
                } else {
                    notes.push(format!(
                        "line {}: {k} with {} numbers (1 or 3 expected); ignored",
                        n + 1,
                        values.len()
                    ));
                }
                out.push(b'\n');
                continue;
            }
        }
        out.extend_from_slice(line);
        out.push(b'\n');
    }
    (out, notes)
}
