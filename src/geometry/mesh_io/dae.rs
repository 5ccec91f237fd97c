//! COLLADA (`.dae`), the format of most ROS robot descriptions' visual meshes and of some of
//! their collision meshes, read through `roxmltree`: the triangles of every geometry the
//! scene instances, placed by their nodes' transforms and scaled to metres by the asset's
//! `<unit>`. Like RViz and MoveIt, the asset's `<up_axis>` is not applied: the vertices stay in
//! the frame they were written in, which is what a URDF's link frame means for them.
//!
//! Polygons (`<polylist>`, `<polygons>`, `<trifans>`, `<tristrips>`) become triangles; lines and
//! points are no surface and are left out. Materials, textures and skinned controllers are not
//! read (a warning says so), and normals are computed from the triangles.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix4, Point3, Unit, Vector3};

use super::{DEFAULT_GREY, MeshError, RawMesh};
use crate::geometry::mesh::Mesh;
use crate::geometry::mesh_ops::{MeshLimits, MeshProblem};

const FORMAT: &str = "COLLADA";

/// Deepest nesting of nodes followed (`<instance_node>` can refer in a circle).
const MAX_NODE_DEPTH: usize = 64;

pub(super) fn read(path: &Path, limits: &MeshLimits) -> Result<RawMesh, MeshError> {
    let bytes = std::fs::read(path).map_err(|e| MeshError::read(path, e))?;
    let text = std::str::from_utf8(&bytes)
        .map_err(|e| MeshError::parse(path, FORMAT, format!("not UTF-8 text: {e}")))?;
    let doc = roxmltree::Document::parse(text).map_err(|e| MeshError::parse(path, FORMAT, e))?;
    let root = doc.root_element();
    if root.tag_name().name() != "COLLADA" {
        return Err(MeshError::parse(
            path,
            FORMAT,
            format!(
                "the root element is <{}>, not <COLLADA>",
                root.tag_name().name()
            ),
        ));
    }
    let mut reader = Reader {
        doc: &doc,
        path,
        limits,
        ids: doc
            .descendants()
            .filter_map(|n| n.attribute("id").map(|id| (id, n)))
            .collect(),
        mesh: Mesh {
            positions: Vec::new(),
            normals: Vec::new(),
            uvs: None,
            colors: None,
            triangles: Vec::new(),
            texture: None,
            base_color: DEFAULT_GREY,
        },
        warnings: Vec::new(),
    };
    let unit = reader.unit(root)?;
    let placed = Matrix4::new_scaling(unit);
    let visual_scene = child(root, "scene")
        .and_then(|s| child(s, "instance_visual_scene"))
        .map(|i| reader.target(i, "visual_scene"))
        .transpose()?
        .or_else(|| child(root, "library_visual_scenes").and_then(|l| child(l, "visual_scene")));
    match visual_scene {
        Some(scene) => {
            for node in children(scene, "node") {
                reader.node(node, &placed, 0)?;
            }
        }
        // No scene: every geometry as written.
        None => {
            for library in children(root, "library_geometries") {
                for geometry in children(library, "geometry") {
                    reader.geometry(geometry, &placed)?;
                }
            }
        }
    }
    if root
        .descendants()
        .any(|n| n.has_tag_name("library_images") || n.has_tag_name("library_materials"))
    {
        reader.warnings.push(format!(
            "{}: COLLADA materials and textures are not read; the mesh is grey",
            path.display()
        ));
    }
    Ok(RawMesh {
        mesh: reader.mesh,
        file_normals: false,
        warnings: reader.warnings,
    })
}

/// The document, its elements by id, and the mesh being built.
struct Reader<'a, 'input> {
    doc: &'a roxmltree::Document<'input>,
    path: &'a Path,
    limits: &'a MeshLimits,
    ids: HashMap<&'a str, roxmltree::Node<'a, 'input>>,
    mesh: Mesh,
    warnings: Vec<String>,
}

type Node<'a, 'input> = roxmltree::Node<'a, 'input>;

fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    node.children().find(|c| c.has_tag_name(name))
}

fn children<'a, 'input: 'a>(
    node: Node<'a, 'input>,
    name: &'a str,
) -> impl Iterator<Item = Node<'a, 'input>> + 'a {
    node.children().filter(move |c| c.has_tag_name(name))
}

impl<'a, 'input> Reader<'a, 'input> {
    /// A parse error at `node`'s line.
    fn error(&self, node: Node<'_, '_>, message: impl std::fmt::Display) -> MeshError {
        let at = self.doc.text_pos_at(node.range().start);
        MeshError::parse(
            self.path,
            FORMAT,
            format!("line {}: <{}>: {message}", at.row, node.tag_name().name()),
        )
    }

    fn unit(&self, root: Node<'_, '_>) -> Result<f64, MeshError> {
        let Some(unit) = child(root, "asset").and_then(|a| child(a, "unit")) else {
            return Ok(1.0);
        };
        let metres = unit.attribute("meter").unwrap_or("1");
        match metres.parse::<f64>() {
            Ok(m) if m.is_finite() && m > 0.0 => Ok(m),
            _ => Err(self.error(
                unit,
                format!("meter={metres:?} must be a finite number > 0"),
            )),
        }
    }

    /// The element a `url`/`source` reference (`#id`) names, which must be a `<kind>`.
    fn target_of(
        &self,
        at: Node<'a, 'input>,
        reference: &str,
        kind: &str,
    ) -> Result<Node<'a, 'input>, MeshError> {
        let id = reference.strip_prefix('#').ok_or_else(|| {
            self.error(
                at,
                format!("{reference:?}: only references within the file (#id) are read"),
            )
        })?;
        match self.ids.get(id) {
            Some(n) if n.has_tag_name(kind) => Ok(*n),
            Some(n) => Err(self.error(
                at,
                format!(
                    "{reference:?} is a <{}>, not a <{kind}>",
                    n.tag_name().name()
                ),
            )),
            None => Err(self.error(at, format!("{reference:?} names no element"))),
        }
    }

    /// The element an instance's `url` names.
    fn target(
        &self,
        instance: Node<'a, 'input>,
        kind: &str,
    ) -> Result<Node<'a, 'input>, MeshError> {
        let url = instance
            .attribute("url")
            .ok_or_else(|| self.error(instance, "has no url"))?;
        self.target_of(instance, url, kind)
    }

    /// The whitespace-separated values of `node`'s text, each `what` ("a number"), at most
    /// `limit` of them (checked before a corrupt file makes the list huge).
    fn words<T: std::str::FromStr>(
        &self,
        node: Node<'_, '_>,
        what: &str,
        limit: usize,
    ) -> Result<Vec<T>, MeshError> {
        let mut values = Vec::new();
        for word in node.text().unwrap_or("").split_whitespace() {
            if values.len() >= limit {
                return Err(self.too_large("values in a list", limit));
            }
            values.push(
                word.parse()
                    .map_err(|_| self.error(node, format!("{word:?} is not {what}")))?,
            );
        }
        Ok(values)
    }

    fn numbers(&self, node: Node<'_, '_>) -> Result<Vec<f64>, MeshError> {
        let values: Vec<f64> =
            self.words(node, "a number", self.limits.max_vertices.saturating_mul(4))?;
        match values.iter().find(|v| !v.is_finite()) {
            Some(v) => Err(self.error(node, format!("{v} is not finite"))),
            None => Ok(values),
        }
    }

    fn indices(&self, node: Node<'_, '_>) -> Result<Vec<usize>, MeshError> {
        self.words(
            node,
            "an index",
            self.limits.max_triangles.saturating_mul(24),
        )
    }

    /// The indices of a primitive's one `<p>` (none when it has none).
    fn corner_indices(&self, primitive: Node<'_, '_>) -> Result<Vec<usize>, MeshError> {
        child(primitive, "p").map_or(Ok(Vec::new()), |p| self.indices(p))
    }

    fn too_large(&self, what: &'static str, limit: usize) -> MeshError {
        MeshError::invalid(
            self.path,
            MeshProblem::TooLarge {
                what,
                value: format!("more than {limit}"),
                limit: limit.to_string(),
            },
        )
    }

    /// A node: its transforms applied in order after `parent`, then what it instances and its
    /// child nodes.
    fn node(
        &mut self,
        node: Node<'a, 'input>,
        parent: &Matrix4<f64>,
        depth: usize,
    ) -> Result<(), MeshError> {
        if depth > MAX_NODE_DEPTH {
            return Err(self.error(
                node,
                format!("nodes nest deeper than {MAX_NODE_DEPTH} (an <instance_node> circle?)"),
            ));
        }
        let mut placed = *parent;
        for element in node.children().filter(roxmltree::Node::is_element) {
            match element.tag_name().name() {
                "matrix" => {
                    let v = self.fixed::<16>(element)?;
                    placed *= Matrix4::from_row_slice(&v);
                }
                "translate" => {
                    let v = self.fixed::<3>(element)?;
                    placed *= Matrix4::new_translation(&Vector3::from(v));
                }
                "rotate" => {
                    let [x, y, z, degrees] = self.fixed::<4>(element)?;
                    let axis = Unit::try_new(Vector3::new(x, y, z), 1e-12)
                        .ok_or_else(|| self.error(element, "the axis is zero"))?;
                    placed *= Matrix4::from_axis_angle(&axis, degrees.to_radians());
                }
                "scale" => {
                    let v = self.fixed::<3>(element)?;
                    placed *= Matrix4::new_nonuniform_scaling(&Vector3::from(v));
                }
                "lookat" | "skew" => {
                    return Err(self.error(element, "this transform is not supported"));
                }
                "instance_geometry" => {
                    let geometry = self.target(element, "geometry")?;
                    self.geometry(geometry, &placed)?;
                }
                "instance_node" => {
                    let target = self.target(element, "node")?;
                    self.node(target, &placed, depth + 1)?;
                }
                "node" => self.node(element, &placed, depth + 1)?,
                "instance_controller" => self.warnings.push(format!(
                    "{}: a skinned or morphed <instance_controller> is not read",
                    self.path.display()
                )),
                _ => {}
            }
        }
        Ok(())
    }

    fn fixed<const N: usize>(&self, node: Node<'_, '_>) -> Result<[f64; N], MeshError> {
        let v = self.numbers(node)?;
        v.try_into()
            .map_err(|v: Vec<f64>| self.error(node, format!("has {} numbers, not {N}", v.len())))
    }

    /// A geometry's surface primitives, their positions placed by `placed`.
    fn geometry(
        &mut self,
        geometry: Node<'a, 'input>,
        placed: &Matrix4<f64>,
    ) -> Result<(), MeshError> {
        let Some(mesh) = child(geometry, "mesh") else {
            self.warnings.push(format!(
                "{}: geometry {:?} is not a <mesh> and is not read",
                self.path.display(),
                geometry.attribute("id").unwrap_or("")
            ));
            return Ok(());
        };
        // A mirroring placement turns triangles inside out: their order is flipped back.
        let mirrored = placed.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
        // Primitives of one mesh share its <vertices>: placed once, at (first index, count).
        let mut placed_vertices: HashMap<roxmltree::NodeId, (usize, usize)> = HashMap::new();
        for primitive in mesh.children().filter(roxmltree::Node::is_element) {
            let name = primitive.tag_name().name();
            if !matches!(
                name,
                "triangles" | "polylist" | "polygons" | "trifans" | "tristrips"
            ) {
                continue;
            }
            let (vertices, stride, vertex_offset) = self.primitive_inputs(primitive)?;
            let (base, count) = match placed_vertices.get(&vertices.id()) {
                Some(&known) => known,
                None => {
                    let positions = self.positions(vertices)?;
                    let base = self.mesh.positions.len();
                    if base + positions.len() > self.limits.max_vertices {
                        return Err(self.too_large("vertices", self.limits.max_vertices));
                    }
                    for p in &positions {
                        let q = placed.transform_point(&Point3::from(*p));
                        self.mesh
                            .positions
                            .push([q.x as f32, q.y as f32, q.z as f32]);
                    }
                    placed_vertices.insert(vertices.id(), (base, positions.len()));
                    (base, positions.len())
                }
            };
            let corner = |k: usize| k * stride + vertex_offset;
            let polygons: Vec<(Vec<usize>, bool)> = match name {
                "triangles" => {
                    let p = self.corner_indices(primitive)?;
                    let corners = p.len() / stride;
                    (0..corners / 3)
                        .map(|t| ((0..3).map(|k| p[corner(3 * t + k)]).collect(), false))
                        .collect()
                }
                "polylist" => {
                    let counts = match child(primitive, "vcount") {
                        Some(v) => self.indices(v)?,
                        None => Vec::new(),
                    };
                    let p = self.corner_indices(primitive)?;
                    let mut start = 0;
                    let mut polygons = Vec::with_capacity(counts.len());
                    for n in counts {
                        if (start + n) * stride > p.len() {
                            return Err(
                                self.error(primitive, "<vcount> counts more corners than <p> has")
                            );
                        }
                        polygons.push(((start..start + n).map(|k| p[corner(k)]).collect(), false));
                        start += n;
                    }
                    polygons
                }
                // One polygon, fan or strip per <p>.
                _ => {
                    let mut polygons = Vec::new();
                    for p in children(primitive, "p") {
                        let p = self.indices(p)?;
                        let corners: Vec<usize> =
                            (0..p.len() / stride).map(|k| p[corner(k)]).collect();
                        polygons.push((corners, name == "tristrips"));
                    }
                    polygons
                }
            };
            for (corners, strip) in polygons {
                self.add_polygon(base, count, &corners, strip, mirrored)?;
            }
        }
        Ok(())
    }

    /// The `<vertices>` element a primitive's VERTEX input names, the number of indices per
    /// corner (the largest input offset + 1) and the VERTEX input's offset.
    fn primitive_inputs(
        &self,
        primitive: Node<'a, 'input>,
    ) -> Result<(Node<'a, 'input>, usize, usize), MeshError> {
        let mut stride = 0;
        let mut vertex = None;
        for input in children(primitive, "input") {
            let offset: usize = input
                .attribute("offset")
                .unwrap_or("0")
                .parse()
                .map_err(|_| self.error(input, "offset is not an index"))?;
            if offset > 64 {
                return Err(self.error(input, format!("offset {offset} is implausible")));
            }
            stride = stride.max(offset + 1);
            if input.attribute("semantic") == Some("VERTEX") {
                let source = input
                    .attribute("source")
                    .ok_or_else(|| self.error(input, "has no source"))?;
                vertex = Some((self.target_of(input, source, "vertices")?, offset));
            }
        }
        let (vertices, offset) =
            vertex.ok_or_else(|| self.error(primitive, "has no VERTEX input"))?;
        Ok((vertices, stride, offset))
    }

    /// The positions a `<vertices>` element's POSITION input names (the first three values of
    /// each of its accessor's strides).
    fn positions(&self, vertices: Node<'a, 'input>) -> Result<Vec<[f64; 3]>, MeshError> {
        let input = children(vertices, "input")
            .find(|i| i.attribute("semantic") == Some("POSITION"))
            .ok_or_else(|| self.error(vertices, "has no POSITION input"))?;
        let source_ref = input
            .attribute("source")
            .ok_or_else(|| self.error(input, "has no source"))?;
        let source = self.target_of(input, source_ref, "source")?;
        let array = child(source, "float_array")
            .ok_or_else(|| self.error(source, "has no <float_array>"))?;
        let values = self.numbers(array)?;
        let stride = child(source, "technique_common")
            .and_then(|t| child(t, "accessor"))
            .and_then(|a| a.attribute("stride"))
            .map_or(Ok(3), str::parse::<usize>)
            .map_err(|_| self.error(source, "the accessor's stride is not a count"))?;
        if stride < 3 {
            return Err(self.error(source, format!("stride {stride}: positions need 3 values")));
        }
        Ok(values
            .chunks_exact(stride)
            .map(|c| [c[0], c[1], c[2]])
            .collect())
    }

    /// A polygon fanned (or a strip stripped) into triangles of the mesh.
    fn add_polygon(
        &mut self,
        base: usize,
        count: usize,
        corners: &[usize],
        strip: bool,
        mirrored: bool,
    ) -> Result<(), MeshError> {
        if let Some(&index) = corners.iter().find(|&&i| i >= count) {
            return Err(MeshError::invalid(
                self.path,
                MeshProblem::IndexOutOfRange {
                    triangle: self.mesh.triangles.len(),
                    index: i64::try_from(index).unwrap_or(i64::MAX),
                    vertex_count: count,
                },
            ));
        }
        for k in 2..corners.len() {
            let mut t = if strip {
                if k % 2 == 0 {
                    [corners[k - 2], corners[k - 1], corners[k]]
                } else {
                    [corners[k - 1], corners[k - 2], corners[k]]
                }
            } else {
                [corners[0], corners[k - 1], corners[k]]
            };
            if mirrored {
                t.swap(1, 2);
            }
            if self.mesh.triangles.len() >= self.limits.max_triangles {
                return Err(self.too_large("triangles", self.limits.max_triangles));
            }
            self.mesh.triangles.push(t.map(|i| (base + i) as u32));
        }
        Ok(())
    }
}
