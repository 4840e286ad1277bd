//! Offscreen rendering with MuJoCo's own renderer on an EGL pbuffer (Mesa's software device
//! works with no display and no GPU): RGB, depth in metres and per-pixel segmentation.
//!
//! mujoco-rs's `MjRenderer` cannot switch its scene to segmentation, so this module owns its
//! GL context, `MjrContext` and `MjvScene`. Everything here lives on the world thread: a GL
//! context is bound to the thread that made it current.

use std::num::NonZeroU32;

use ace_core::{Channels, Error, Result};
use glutin::api::egl::context::PossiblyCurrentContext;
use glutin::api::egl::device::Device;
use glutin::api::egl::display::Display;
use glutin::api::egl::surface::Surface;
use glutin::config::{ConfigSurfaceTypes, ConfigTemplateBuilder};
use glutin::context::{ContextApi, ContextAttributesBuilder, GlProfile, Version};
use glutin::prelude::{GlDisplay, NotCurrentGlContext, PossiblyCurrentGlContext};
use glutin::surface::{PbufferSurface, SurfaceAttributesBuilder};
use mujoco_rs::prelude::*;

/// An EGL pbuffer context, current on the world thread.
struct Gl {
    context: PossiblyCurrentContext,
    surface: Surface<PbufferSurface>,
}

fn gl_error(what: &str, e: impl std::fmt::Display) -> Error {
    Error::backend(format!(
        "offscreen OpenGL: {what}: {e} (needs EGL, e.g. Debian's libegl1 and libegl-mesa0 for Mesa's software renderer)"
    ))
}

impl Gl {
    fn new(width: u32, height: u32) -> Result<Self> {
        let (w, h) = (
            NonZeroU32::new(width).ok_or_else(|| Error::config("render width must be > 0"))?,
            NonZeroU32::new(height).ok_or_else(|| Error::config("render height must be > 0"))?,
        );
        let devices = Device::query_devices().map_err(|e| gl_error("no EGL devices", e))?;
        let mut last = None;
        for device in devices {
            match Self::on_device(&device, w, h) {
                Ok(gl) => return Ok(gl),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or_else(|| gl_error("no EGL device", "none listed")))
    }

    fn on_device(device: &Device, w: NonZeroU32, h: NonZeroU32) -> Result<Self> {
        // SAFETY: the device comes from query_devices and outlives the display.
        let display =
            unsafe { Display::with_device(device, None) }.map_err(|e| gl_error("display", e))?;
        let template = ConfigTemplateBuilder::new()
            .with_surface_type(ConfigSurfaceTypes::PBUFFER)
            .with_alpha_size(0)
            .with_depth_size(24)
            .with_stencil_size(8)
            .build();
        // SAFETY: the display is valid and the template asks only for standard attributes.
        let config = unsafe { display.find_configs(template) }
            .map_err(|e| gl_error("configs", e))?
            .next()
            .ok_or_else(|| gl_error("configs", "no pbuffer config"))?;
        let attrs = ContextAttributesBuilder::new()
            .with_profile(GlProfile::Compatibility)
            .with_context_api(ContextApi::OpenGl(Some(Version::new(2, 0))))
            .build(None);
        // SAFETY: display and config are valid.
        let context = unsafe { display.create_context(&config, &attrs) }
            .map_err(|e| gl_error("context", e))?;
        let surface_attrs = SurfaceAttributesBuilder::<PbufferSurface>::new().build(w, h);
        // SAFETY: display and config are valid, the size is non-zero.
        let surface = unsafe { display.create_pbuffer_surface(&config, &surface_attrs) }
            .map_err(|e| gl_error("pbuffer", e))?;
        let context = context
            .make_current(&surface)
            .map_err(|e| gl_error("make current", e))?;
        Ok(Gl { context, surface })
    }

    fn make_current(&self) -> Result<()> {
        self.context
            .make_current(&self.surface)
            .map_err(|e| gl_error("make current", e))
    }
}

/// One rendered view: what was asked for.
pub(crate) struct Images {
    pub(crate) rgb: Option<Vec<u8>>,
    pub(crate) depth: Option<Vec<f32>>,
    /// Body id + 1 per pixel (0 = nothing, or a world-body geom such as the table).
    pub(crate) segmentation: Option<Vec<u32>>,
}

/// The offscreen renderer of one model.
///
/// Fields drop in declaration order: the MuJoCo context frees GL objects, so it must go while
/// the GL context (declared last) is still alive.
pub(crate) struct Renderer {
    context: MjrContext,
    scene: MjvScene,
    option: MjvOption,
    width: u32,
    height: u32,
    near: f32,
    far: f32,
    gl: Gl,
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // mjr_freeContext needs this GL context current on this thread.
        let _ = self.gl.make_current();
    }
}

impl Renderer {
    pub(crate) fn new(model: &MjModel, width: u32, height: u32) -> Result<Self> {
        let gl = Gl::new(width, height)?;
        let vis = model.vis();
        if width > vis.global.offwidth as u32 || height > vis.global.offheight as u32 {
            return Err(Error::config(format!(
                "render size {width}×{height} exceeds the scene's offscreen buffer {}×{} (<visual><global offwidth offheight>)",
                vis.global.offwidth, vis.global.offheight
            )));
        }
        // SAFETY: the GL context was made current on this thread just above.
        let mut context = unsafe { MjrContext::new(model) };
        context.offscreen();
        let scene = MjvScene::new(model, model.ffi().ngeom as usize + 64);
        let extent = model.stat().extent as f32;
        Ok(Renderer {
            context,
            scene,
            option: MjvOption::default(),
            width,
            height,
            near: vis.map.znear * extent,
            far: vis.map.zfar * extent,
            gl,
        })
    }

    /// Renders camera `cam_id`: the images `want` names, in as few passes as they allow.
    ///
    /// Colour needs the lit pass, segmentation its own flat-coloured pass; depth comes with
    /// either. `flat_depth` (set for a camera that renders segmentation) reads depth from the
    /// flat pass, so depth + segmentation is one pass and every capture of that camera gives
    /// the same depth whatever else it asks for. The two passes' depth differs: MuJoCo draws
    /// the flat pass without multisampling, so its depth is the surface at each pixel centre
    /// (and agrees with the labels pixel for pixel), while the lit pass's is resolved from an
    /// anti-aliasing sample off the centre (~0.6 mm on the table; at object edges one can be
    /// the object and the other the background; `tests/mujoco_world.rs`).
    pub(crate) fn render<M: mujoco_rs::wrappers::mj_model::traits::ModelType>(
        &mut self,
        data: &mut MjData<M>,
        cam_id: usize,
        want: Channels,
        flat_depth: bool,
    ) -> Result<Images> {
        self.gl.make_current()?;
        let (w, h) = (self.width as usize, self.height as usize);
        let vp = MjrRectangle::new(0, 0, w as i32, h as i32);
        let mut camera = MjvCamera::new_fixed(cam_id);
        self.scene
            .update(data, &self.option, &MjvPerturb::default(), &mut camera);
        let mut rgb = want.rgb.then(|| vec![0u8; w * h * 3]);
        let mut depth = want.depth.then(|| vec![0f32; w * h]);
        let flat_depth = want.depth && (flat_depth || want.segmentation);
        if want.rgb || (want.depth && !flat_depth) {
            self.scene.render(&vp, &self.context);
            let lit_depth = depth.as_deref_mut().filter(|_| !flat_depth);
            self.context
                .read_pixels(rgb.as_deref_mut(), lit_depth, &vp)
                .map_err(|e| Error::backend(format!("reading pixels: {e}")))?;
        }
        let segmentation = if want.segmentation || flat_depth {
            let ids = self.flat_pass(&vp, depth.as_deref_mut().filter(|_| flat_depth))?;
            want.segmentation.then(|| self.bodies(&ids, data.model()))
        } else {
            None
        };
        if let Some(rgb) = rgb.as_mut() {
            flip_rows(rgb, h, w * 3);
        }
        if let Some(d) = depth.as_mut() {
            flip_rows(d, h, w);
            let (near, far) = (self.near, self.far);
            // The z-buffer holds a non-linear value; this turns it into metres along the axis.
            for v in d.iter_mut() {
                *v = near / (1.0 - *v * (1.0 - near / far));
            }
        }
        Ok(Images {
            rgb,
            depth,
            segmentation,
        })
    }

    /// The segmentation pass: each geom drawn flat in a colour encoding its index; reads the
    /// depth buffer into `depth` too when given (rows bottom-up, as GL gives them).
    fn flat_pass(&mut self, vp: &MjrRectangle, depth: Option<&mut [f32]>) -> Result<Vec<u8>> {
        let (w, h) = (self.width as usize, self.height as usize);
        let flags = self.scene.flags_mut();
        flags[MjtRndFlag::mjRND_SEGMENT as usize] = 1;
        flags[MjtRndFlag::mjRND_IDCOLOR as usize] = 1;
        self.scene.render(vp, &self.context);
        let mut ids = vec![0u8; w * h * 3];
        let read = self.context.read_pixels(Some(&mut ids), depth, vp);
        let flags = self.scene.flags_mut();
        flags[MjtRndFlag::mjRND_SEGMENT as usize] = 0;
        flags[MjtRndFlag::mjRND_IDCOLOR as usize] = 0;
        read.map_err(|e| Error::backend(format!("reading segmentation: {e}")))?;
        flip_rows(&mut ids, h, w * 3);
        Ok(ids)
    }

    /// The flat pass's colours as body id + 1 per pixel.
    fn bodies(&self, ids: &[u8], model: &MjModel) -> Vec<u32> {
        // IDCOLOR encodes (index of the scene geom + 1) in RGB; the scene geom names its object.
        let geoms = self.scene.geoms();
        let body_of_geom = model.geom_bodyid();
        let mut out = Vec::with_capacity(ids.len() / 3);
        for px in ids.chunks_exact(3) {
            let seg = px[0] as usize | (px[1] as usize) << 8 | (px[2] as usize) << 16;
            let body = if seg == 0 {
                0
            } else {
                match geoms.get(seg - 1) {
                    Some(g) if g.objtype == MjtObj::mjOBJ_GEOM as i32 && g.objid >= 0 => {
                        body_of_geom
                            .get(g.objid as usize)
                            .map(|&b| b as u32)
                            .unwrap_or(0)
                    }
                    _ => 0,
                }
            };
            // Body 0 is the world (table, zones, floor): background.
            out.push(if body == 0 { 0 } else { body + 1 });
        }
        out
    }
}

fn flip_rows<T: Copy>(buf: &mut [T], rows: usize, row_len: usize) {
    for r in 0..rows / 2 {
        let (top, bottom) = buf.split_at_mut((rows - 1 - r) * row_len);
        top[r * row_len..(r + 1) * row_len].swap_with_slice(&mut bottom[..row_len]);
    }
}
