//! The renderer: validates a request, moves vertices into the camera frame, and drives
//! assembly, rasterisation and shading into buffers it keeps between frames.

use super::camera::{Projector, validate_intrinsics};
use super::frame::Frame;
use super::frustum::Frustum;
use super::instance::Instance;
use super::lighting::{Light, Lighting};
use super::material::Albedo;
use super::pipeline::{Assembler, Piece};
use super::raster::{Interpolator, pixel_bounds, rasterize};
use super::roi::{Rect, Roi};
use super::shading::{ATTRS, Surface, TriangleShader, vertex_attributes};
use super::transform::{CamVertex, Rigid, transform_positions};
use super::{MIN_NEAR_PLANE, RenderError};
use crate::config::CameraIntrinsics;

/// Near plane used unless [`Renderer::set_near_plane`] says otherwise, m: closer than the
/// wrist camera's minimum range, so it never hides a surface the sensor could see.
pub const DEFAULT_NEAR_PLANE: f64 = 0.01;

/// Renders depth, instance-id and colour images of meshes seen by a pinhole camera.
///
/// Owns its images and scratch space: after the first frame at a given image size (and, for
/// scratch, scene size) it renders without allocating. Single-threaded by design; run one
/// renderer per thread to render hypotheses in parallel.
#[derive(Debug)]
pub struct Renderer {
    near: f32,
    frame: Frame,
    /// Camera-frame vertices of every instance of the current call, concatenated.
    vertices: Vec<CamVertex>,
    /// Shading attributes, parallel to `vertices` (colour renders only).
    attrs: Vec<[f32; ATTRS]>,
    lights: Vec<Light>,
}

impl Default for Renderer {
    fn default() -> Self {
        Self::new()
    }
}

/// Per-call quantities shared by every triangle.
struct View {
    projector: Projector,
    frustum: Frustum,
    /// Pixels this call may write.
    clip: Rect,
    width: usize,
}

impl Renderer {
    /// A renderer with the default near plane and no buffers yet.
    #[must_use]
    pub fn new() -> Self {
        Self {
            near: DEFAULT_NEAR_PLANE as f32,
            frame: Frame::default(),
            vertices: Vec::new(),
            attrs: Vec::new(),
            lights: Vec::new(),
        }
    }

    /// Sets the near clipping plane, m: surfaces closer than `near` are cut away.
    ///
    /// # Errors
    /// [`RenderError::InvalidNearPlane`] unless `near` is finite and at least
    /// [`MIN_NEAR_PLANE`].
    pub fn set_near_plane(&mut self, near: f64) -> Result<(), RenderError> {
        if !(near.is_finite() && near >= MIN_NEAR_PLANE) {
            return Err(RenderError::InvalidNearPlane(near));
        }
        self.near = near as f32;
        Ok(())
    }

    /// The near clipping plane, m.
    #[must_use]
    pub fn near_plane(&self) -> f64 {
        f64::from(self.near)
    }

    /// Width of the current images, px (0 before the first render).
    #[must_use]
    pub fn width(&self) -> u32 {
        self.frame.width
    }

    /// Height of the current images, px.
    #[must_use]
    pub fn height(&self) -> u32 {
        self.frame.height
    }

    /// Depth along the optical axis, m, row-major; 0 where no surface was drawn.
    #[must_use]
    pub fn depth(&self) -> &[f32] {
        &self.frame.depth
    }

    /// Id of the instance visible at each pixel, row-major; 0 for background.
    #[must_use]
    pub fn ids(&self) -> &[u16] {
        &self.frame.ids
    }

    /// RGB8 image, row-major, 3 bytes a pixel, black background; `None` unless the last
    /// render was [`Self::render_rgb`].
    #[must_use]
    pub fn rgb(&self) -> Option<&[u8]> {
        self.frame.rgb_valid.then_some(self.frame.rgb.as_slice())
    }

    /// Renders the depth and id images of `instances`, writing only inside `roi` (the whole
    /// image when `None`); every other pixel reads as background.
    ///
    /// # Errors
    /// Any [`RenderError`] about the intrinsics, region, poses or meshes; the previous frame
    /// is then left as it was.
    pub fn render_depth(
        &mut self,
        intrinsics: &CameraIntrinsics,
        instances: &[Instance<'_>],
        roi: Option<Roi>,
    ) -> Result<(), RenderError> {
        let view = self.prepare(intrinsics, instances, roi)?;
        self.frame.begin(intrinsics.width, intrinsics.height, false);
        let (depth, ids) = (
            self.frame.depth.as_mut_slice(),
            self.frame.ids.as_mut_slice(),
        );
        let width = view.width;
        let touched = for_each_piece(
            instances,
            &self.vertices,
            &view,
            |_| [],
            |inst, piece: &Piece<0>, bounds, interp| {
                let id = inst.id;
                rasterize(&piece.tri, bounds, interp, |x, y, inv_z| {
                    let i = y as usize * width + x as usize;
                    if nearer(inv_z, depth[i]) {
                        depth[i] = 1.0 / inv_z;
                        ids[i] = id;
                    }
                });
            },
        );
        self.frame.finish(touched);
        Ok(())
    }

    /// Renders depth, ids and colour: albedo from each mesh's texture (with uvs), else its
    /// vertex colours, else its base colour, times Lambertian irradiance from `lighting`.
    ///
    /// # Errors
    /// As [`Self::render_depth`], plus invalid normals, uvs, colours, texture or lighting.
    pub fn render_rgb(
        &mut self,
        intrinsics: &CameraIntrinsics,
        instances: &[Instance<'_>],
        lighting: &Lighting,
        roi: Option<Roi>,
    ) -> Result<(), RenderError> {
        lighting.validate()?;
        for (i, inst) in instances.iter().enumerate() {
            inst.validate_appearance(i)?;
        }
        let view = self.prepare(intrinsics, instances, roi)?;
        self.lights.clear();
        self.lights.extend(lighting.lights.iter().map(Light::new));
        self.attrs.clear();
        for inst in instances {
            vertex_attributes(inst.mesh, &Rigid::new(&inst.pose), &mut self.attrs);
        }
        self.frame.begin(intrinsics.width, intrinsics.height, true);
        let frame = &mut self.frame;
        let (depth, ids, rgb) = (
            frame.depth.as_mut_slice(),
            frame.ids.as_mut_slice(),
            frame.rgb.as_mut_slice(),
        );
        let width = view.width;
        let attrs = &self.attrs;
        let lights = &self.lights;
        let touched = for_each_piece(
            instances,
            &self.vertices,
            &view,
            |i| attrs[i],
            |inst, piece: &Piece<ATTRS>, bounds, interp| {
                let surface = Surface {
                    albedo: Albedo::of(inst.mesh),
                    ambient: lighting.ambient,
                    lights,
                    projector: view.projector,
                };
                let shader = TriangleShader::new(piece, interp);
                let id = inst.id;
                rasterize(&piece.tri, bounds, interp, |x, y, inv_z| {
                    let i = y as usize * width + x as usize;
                    if nearer(inv_z, depth[i]) {
                        let z = 1.0 / inv_z;
                        depth[i] = z;
                        ids[i] = id;
                        rgb[3 * i..3 * i + 3].copy_from_slice(&shader.shade(&surface, x, y, z));
                    }
                });
            },
        );
        self.frame.finish(touched);
        Ok(())
    }

    /// Validates the geometric inputs and fills `self.vertices`, before any image is touched.
    fn prepare(
        &mut self,
        intrinsics: &CameraIntrinsics,
        instances: &[Instance<'_>],
        roi: Option<Roi>,
    ) -> Result<View, RenderError> {
        validate_intrinsics(intrinsics)?;
        let (w, h) = (intrinsics.width, intrinsics.height);
        let roi = roi.unwrap_or(Roi::full(w, h));
        roi.validate(w, h)?;
        let clip = Rect::from(roi);
        let projector = Projector::new(intrinsics);
        let frustum = Frustum::new(&projector, w, h, clip, self.near);
        self.vertices.clear();
        for (i, inst) in instances.iter().enumerate() {
            inst.validate_geometry(i)?;
            let rigid = Rigid::new(&inst.pose);
            transform_positions(
                &inst.mesh.positions,
                &rigid,
                &frustum,
                &projector,
                i,
                &mut self.vertices,
            )?;
        }
        Ok(View {
            projector,
            frustum,
            clip,
            width: w as usize,
        })
    }
}

/// The depth test: whether a surface at inverse depth `inv_z` is in front of the stored depth
/// `z` (0 = nothing yet). `inv_z · z > 1` is `1/inv_z < z` without dividing for the pixels that
/// fail.
#[inline]
fn nearer(inv_z: f32, z: f32) -> bool {
    z == 0.0 || inv_z * z > 1.0
}

/// Assembles every triangle of every instance and calls `draw(instance, piece, bounds,
/// interpolator)` for each piece that may cover a pixel of the view. `attrs` takes an index
/// into the call's concatenated vertices. Returns the union of the bounds drawn into.
fn for_each_piece<const N: usize>(
    instances: &[Instance<'_>],
    vertices: &[CamVertex],
    view: &View,
    attrs: impl Fn(usize) -> [f32; N],
    mut draw: impl FnMut(&Instance<'_>, &Piece<N>, &Rect, &Interpolator),
) -> Rect {
    let mut touched = Rect::EMPTY;
    let mut start = 0;
    for inst in instances {
        let n = inst.mesh.positions.len();
        let asm = Assembler {
            vertices: &vertices[start..start + n],
            frustum: &view.frustum,
            projector: &view.projector,
        };
        let local_attrs = |i: usize| attrs(start + i);
        for &tri in &inst.mesh.triangles {
            asm.triangle(tri, inst.cull_back_faces, &local_attrs, &mut |piece| {
                if let Some(bounds) = pixel_bounds(&piece.tri, &view.clip) {
                    touched = touched.union(&bounds);
                    draw(inst, piece, &bounds, &Interpolator::new(&piece.tri));
                }
            });
        }
        start += n;
    }
    touched
}
