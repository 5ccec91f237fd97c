//! Convex decompositions computed once per object and kept: in memory for the process, and on
//! disk (keyed by a hash of the mesh and the parameters) so that later runs start at once.
//!
//! The disk format is small and private: `PCHULL1\n`, the part count (u32 LE), then per part
//! the point count (u32 LE) and the hull points (3 × f32 LE each). Files are written to a
//! temporary name and renamed, so an interrupted write never leaves a corrupt entry; an
//! unreadable entry is recomputed.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rapier3d::prelude::{SharedShape, Vector};

use super::world::convex_decomposition;
use crate::geometry::Mesh;

const MAGIC: &[u8] = b"PCHULL1\n";

/// VHACD settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DecompositionParams {
    /// Voxel resolution. Default 96: at 48–64 VHACD drops thin features of the built-in
    /// objects (bottle caps, glue nozzles) by 6–10 mm; at 96 the worst vertex of the library
    /// lies 2.9 mm outside its decomposition (measured 2026-12-13).
    pub resolution: u32,
    /// Most convex parts. Default 32.
    pub max_hulls: u32,
}

impl Default for DecompositionParams {
    fn default() -> Self {
        DecompositionParams {
            resolution: 96,
            max_hulls: 32,
        }
    }
}

/// Why a decomposition is unavailable.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DecompositionError {
    /// VHACD produced no convex part (open or degenerate mesh).
    #[error("convex decomposition produced no part (is the mesh closed and non-degenerate?)")]
    Empty,
}

/// Decompositions by content hash.
pub struct ConvexCache {
    dir: Option<PathBuf>,
    memory: Mutex<HashMap<u64, SharedShape>>,
}

impl ConvexCache {
    /// A cache in memory only.
    pub fn in_memory() -> Self {
        ConvexCache {
            dir: None,
            memory: Mutex::new(HashMap::new()),
        }
    }

    /// A cache that also persists to `dir` (created on first write).
    pub fn on_disk(dir: impl Into<PathBuf>) -> Self {
        ConvexCache {
            dir: Some(dir.into()),
            memory: Mutex::new(HashMap::new()),
        }
    }

    /// The default persistent cache: `$PHYSCELL_CACHE`, else `$XDG_CACHE_HOME/physcell`, else
    /// `~/.cache/physcell`, with a `hulls/` folder; in memory if none can be determined.
    pub fn default_location() -> Self {
        let base = std::env::var_os("PHYSCELL_CACHE")
            .map(PathBuf::from)
            .or_else(|| {
                std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("physcell"))
            })
            .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache/physcell")));
        match base {
            Some(b) => Self::on_disk(b.join("hulls")),
            None => Self::in_memory(),
        }
    }

    /// The decomposition of `mesh`, computed at most once per content and parameters.
    pub fn get(
        &self,
        mesh: &Mesh,
        params: DecompositionParams,
    ) -> Result<SharedShape, DecompositionError> {
        let key = content_hash(mesh, params);
        if let Some(s) = self
            .memory
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&key)
        {
            return Ok(s.clone());
        }
        let file = self
            .dir
            .as_ref()
            .map(|d| d.join(format!("{key:016x}.hull")));
        let shape = match file.as_deref().and_then(read_hulls) {
            Some(shape) => shape,
            None => {
                let vhacd = convex_decomposition(
                    &mesh.positions,
                    &mesh.triangles,
                    params.resolution,
                    params.max_hulls,
                )
                .ok_or(DecompositionError::Empty)?;
                // Rebuild from the hull points, exactly as a later run reading the cache does,
                // so that a simulation gives the same result whether or not the cache was warm.
                let parts = hull_points(&vhacd);
                let shape = shape_from_hulls(&parts).ok_or(DecompositionError::Empty)?;
                if let Some(f) = &file
                    && let Err(e) = write_hulls(f, &parts)
                {
                    tracing::warn!("could not write convex cache {}: {e}", f.display());
                }
                shape
            }
        };
        self.memory
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(key, shape.clone());
        Ok(shape)
    }
}

/// FNV-1a over the mesh geometry and the parameters.
fn content_hash(mesh: &Mesh, params: DecompositionParams) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut feed = |bytes: &[u8]| {
        for b in bytes {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for p in &mesh.positions {
        for c in p {
            feed(&c.to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        for i in t {
            feed(&i.to_le_bytes());
        }
    }
    feed(&params.resolution.to_le_bytes());
    feed(&params.max_hulls.to_le_bytes());
    h
}

fn hull_points(shape: &SharedShape) -> Vec<Vec<[f32; 3]>> {
    let parts = shape
        .as_compound()
        .map(|c| c.shapes().to_vec())
        .unwrap_or_default();
    parts
        .iter()
        .filter_map(|(pose, part)| {
            let poly = part.as_convex_polyhedron()?;
            Some(
                poly.points()
                    .iter()
                    .map(|p| {
                        let q = pose.transform_point(*p);
                        [q.x, q.y, q.z]
                    })
                    .collect(),
            )
        })
        .collect()
}

fn shape_from_hulls(parts: &[Vec<[f32; 3]>]) -> Option<SharedShape> {
    let mut shapes = Vec::with_capacity(parts.len());
    for part in parts {
        let points: Vec<Vector> = part.iter().map(|p| Vector::new(p[0], p[1], p[2])).collect();
        shapes.push((
            rapier3d::prelude::Pose::IDENTITY,
            SharedShape::convex_hull(&points)?,
        ));
    }
    (!shapes.is_empty()).then(|| SharedShape::compound(shapes))
}

fn write_hulls(path: &Path, parts: &[Vec<[f32; 3]>]) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&(parts.len() as u32).to_le_bytes());
    for part in parts {
        bytes.extend_from_slice(&(part.len() as u32).to_le_bytes());
        for p in part {
            for c in p {
                bytes.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(&bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path)
}

/// Reads a cache entry; `None` if missing or malformed (it is then recomputed).
fn read_hulls(path: &Path) -> Option<SharedShape> {
    let bytes = std::fs::read(path).ok()?;
    let mut rest = bytes.strip_prefix(MAGIC)?;
    let u32_at = |rest: &mut &[u8]| -> Option<u32> {
        let (head, tail) = rest.split_at_checked(4)?;
        *rest = tail;
        Some(u32::from_le_bytes(head.try_into().ok()?))
    };
    let n_parts = u32_at(&mut rest)?;
    let mut parts = Vec::new();
    for _ in 0..n_parts.min(1024) {
        let n = u32_at(&mut rest)? as usize;
        let (data, tail) = rest.split_at_checked(n.checked_mul(12)?)?;
        rest = tail;
        parts.push(
            data.chunks_exact(12)
                .map(|c| {
                    let f = |i: usize| f32::from_le_bytes(c[i..i + 4].try_into().expect("4 bytes"));
                    [f(0), f(4), f(8)]
                })
                .collect::<Vec<_>>(),
        );
    }
    if !rest.is_empty() {
        return None;
    }
    shape_from_hulls(&parts)
}
