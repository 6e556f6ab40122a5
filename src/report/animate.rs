//! Animations of a system: [`render_rgb`] draws one frame of a [`Pose`] to scale (links, joints,
//! cart and rail where there is one; who is in charge by colour; time and torque as text), and
//! [`write_gif`] plays a sequence of frames back at real-time speed. Imports `env::pose` (plain
//! data) and the shared font.
//! Report layer: imports only `env` (poses), `io` and the rest of `report`, never an algorithm.
//!
//! Frames are drawn with plotters' bitmap backend into memory and mapped onto one fixed 256-colour
//! palette (the figure colours, a grey ramp for the anti-aliased text, a 6x6x6 colour cube for
//! everything else): no per-frame colour quantisation, so a 200-frame GIF takes a fraction of a
//! second.

use std::borrow::Cow;
use std::collections::HashMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::prelude::*;

use super::canvas::{font, register_font};
use crate::env::pose::Pose;

/// Which kind of controller is in charge: the links are drawn in its colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// A swing-up controller (a learned policy, the energy swing-up, a torque sequence).
    SwingUp,
    /// The balance controller (the LQR, evaluated every substep).
    Balance,
}

/// The controller in charge during a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct InCharge {
    /// Shown on the frame, e.g. "LQR" or "SAC swing-up".
    pub name: String,
    pub role: Role,
}

/// What a frame shows besides the pose; `None` fields are left out.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlay {
    /// Seconds since the start of the episode.
    pub time: Option<f64>,
    /// The torque applied (N m), or the force on the cart (N) when `force` is set.
    pub torque: Option<f64>,
    pub controller: Option<InCharge>,
    /// The input is a horizontal force on a cart: shown as `F = … N`.
    pub force: bool,
}

/// One frame of an animation.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub pose: Pose,
    pub overlay: Overlay,
}

/// Colours (Okabe-Ito: distinguishable with the common colour-vision deficiencies).
const SWING_UP: RGBColor = RGBColor(213, 94, 0);
const BALANCE: RGBColor = RGBColor(0, 114, 178);
const NO_CONTROLLER: RGBColor = RGBColor(90, 90, 90);
const JOINT: RGBColor = RGBColor(0, 0, 0);
const RAIL: RGBColor = RGBColor(150, 150, 150);
const CART_FILL: RGBColor = RGBColor(215, 215, 215);
const GUIDE: RGBColor = RGBColor(230, 230, 230);

fn role_colour(c: Option<&InCharge>) -> RGBColor {
    match c.map(|c| c.role) {
        Some(Role::SwingUp) => SWING_UP,
        Some(Role::Balance) => BALANCE,
        None => NO_CONTROLLER,
    }
}

/// One frame as `height` rows of `width` RGB pixels (`3 * width * height` bytes, row-major from
/// the top left: the layout of Gymnasium's `render_mode="rgb_array"`).
///
/// The drawing is to scale: the square of side `2.3 * pose.reach` metres around the origin
/// fills the shorter side of the image, so every frame of a system uses the same scale.
pub fn render_rgb(pose: &Pose, overlay: &Overlay, width: u32, height: u32) -> Result<Vec<u8>> {
    if width < 16 || height < 16 || width > 8192 || height > 8192 {
        bail!("frame size {width}x{height}: expected 16 to 8192 pixels on each side");
    }
    if pose.joints.is_empty() {
        bail!("a pose needs at least one joint");
    }
    let finite = |p: &[f64; 2]| p.iter().all(|v| v.is_finite());
    if !(pose.reach.is_finite() && pose.reach > 0.0 && pose.joints.iter().all(finite)) {
        bail!(
            "pose with non-finite or non-positive size: reach {}, joints {:?}",
            pose.reach,
            pose.joints
        );
    }
    register_font()?;
    let mut buf = vec![255u8; 3 * width as usize * height as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root, pose, overlay, width, height).context("drawing an animation frame")?;
        root.present().context("drawing an animation frame")?;
    }
    Ok(buf)
}

fn draw<DB>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    pose: &Pose,
    overlay: &Overlay,
    width: u32,
    height: u32,
) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let side = width.min(height) as f64;
    let scale = side / (2.3 * pose.reach);
    let (cx, cy) = (width as f64 / 2.0, height as f64 / 2.0);
    let px = |p: [f64; 2]| {
        (
            (cx + scale * p[0]).round() as i32,
            (cy - scale * p[1]).round() as i32,
        )
    };
    let thick = (side / 40.0).max(2.0);

    // A faint circle of the reach and the horizontal through the origin, for orientation.
    root.draw(&Circle::new(
        px([0.0, 0.0]),
        (scale * pose.reach).round() as i32,
        GUIDE.stroke_width(1),
    ))?;
    if let Some(cart) = &pose.cart {
        let (a, b) = (px([cart.rail[0], 0.0]), px([cart.rail[1], 0.0]));
        root.draw(&PathElement::new(vec![a, b], RAIL.stroke_width(3)))?;
        for end in [a, b] {
            root.draw(&PathElement::new(
                vec![(end.0, end.1 - 6), (end.0, end.1 + 6)],
                RAIL.stroke_width(3),
            ))?;
        }
        let (w, h) = (cart.width / 2.0, cart.height / 2.0);
        let corners = (px([cart.x - w, h]), px([cart.x + w, -h]));
        root.draw(&Rectangle::new([corners.0, corners.1], CART_FILL.filled()))?;
        root.draw(&Rectangle::new(
            [corners.0, corners.1],
            JOINT.stroke_width(2),
        ))?;
    } else {
        let a = px([-0.5 * pose.reach, 0.0]);
        let b = px([0.5 * pose.reach, 0.0]);
        root.draw(&PathElement::new(vec![a, b], GUIDE.stroke_width(1)))?;
    }

    let colour = role_colour(overlay.controller.as_ref());
    for pair in pose.joints.windows(2) {
        link(root, px(pair[0]), px(pair[1]), thick, colour)?;
    }
    let r_joint = (thick * 0.45).round().max(2.0) as i32;
    for (i, &j) in pose.joints.iter().enumerate() {
        let last = i + 1 == pose.joints.len() && i > 0;
        let r = if last { r_joint + 2 } else { r_joint };
        root.draw(&Circle::new(px(j), r, JOINT.filled()))?;
    }

    let text_px = (side / 18.0).clamp(10.0, 28.0);
    let style = font(text_px);
    let mut y = (text_px * 0.4) as i32;
    let x = (text_px * 0.5) as i32;
    let line = (text_px * 1.2) as i32;
    if let Some(t) = overlay.time {
        root.draw(&Text::new(format!("t = {t:.2} s"), (x, y), style.clone()))?;
        y += line;
    }
    if let Some(tau) = overlay.torque {
        let text = if overlay.force {
            format!("F = {tau:+.2} N")
        } else {
            format!("τ = {tau:+.2} N·m")
        };
        root.draw(&Text::new(text, (x, y), style.clone()))?;
        y += line;
    }
    if let Some(c) = &overlay.controller {
        root.draw(&Text::new(c.name.clone(), (x, y), style.color(&colour)))?;
    }
    Ok(())
}

/// A link from `a` to `b` (pixels) as a filled bar of `thick` pixels with round ends.
fn link<DB>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    a: (i32, i32),
    b: (i32, i32),
    thick: f64,
    colour: RGBColor,
) -> Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (dx, dy) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
    let len = (dx * dx + dy * dy).sqrt();
    if len > 0.5 {
        let (nx, ny) = (-dy / len * thick / 2.0, dx / len * thick / 2.0);
        let corner = |p: (i32, i32), s: f64| {
            (
                (p.0 as f64 + s * nx).round() as i32,
                (p.1 as f64 + s * ny).round() as i32,
            )
        };
        let quad = vec![
            corner(a, 1.0),
            corner(b, 1.0),
            corner(b, -1.0),
            corner(a, -1.0),
        ];
        root.draw(&Polygon::new(quad, colour.filled()))?;
    }
    let r = (thick / 2.0).round() as i32;
    root.draw(&Circle::new(a, r, colour.filled()))?;
    root.draw(&Circle::new(b, r, colour.filled()))?;
    Ok(())
}

/// Writes `frames` as a looping GIF of `width x height` pixels; frame `k` is shown at
/// `times[k] / speed` seconds (so `speed = 1` plays back in real time). GIF delays are whole
/// centiseconds: each frame's delay is the difference of the rounded display times, so the
/// rounding never accumulates.
pub fn write_gif(
    path: &Path,
    frames: &[Frame],
    times: &[f64],
    width: u32,
    height: u32,
    speed: f64,
) -> Result<()> {
    if frames.is_empty() || frames.len() != times.len() {
        bail!(
            "an animation needs one time per frame and at least one frame ({} frames, {} times)",
            frames.len(),
            times.len()
        );
    }
    if !(speed.is_finite() && speed > 0.0) {
        bail!("playback speed {speed}: expected a positive number");
    }
    if width > u16::MAX as u32 || height > u16::MAX as u32 {
        bail!("GIF frames are at most 65535 pixels on a side, got {width}x{height}");
    }
    let delays = centisecond_delays(times, speed)?;
    let palette = Palette::new();
    let file = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut encoder = gif::Encoder::new(
        BufWriter::new(file),
        width as u16,
        height as u16,
        &palette.flat,
    )
    .with_context(|| format!("writing {}", path.display()))?;
    encoder
        .set_repeat(gif::Repeat::Infinite)
        .with_context(|| format!("writing {}", path.display()))?;
    let mut cache = HashMap::new();
    for (frame, &delay) in frames.iter().zip(&delays) {
        let rgb = render_rgb(&frame.pose, &frame.overlay, width, height)?;
        let indices: Vec<u8> = rgb
            .chunks_exact(3)
            .map(|p| palette.index(&mut cache, [p[0], p[1], p[2]]))
            .collect();
        let out = gif::Frame {
            width: width as u16,
            height: height as u16,
            delay,
            buffer: Cow::Owned(indices),
            ..gif::Frame::default()
        };
        encoder
            .write_frame(&out)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    encoder
        .into_inner()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Per-frame GIF delays (centiseconds) that show frame `k` at `times[k] / speed`; the last frame
/// is held as long as the one before it.
pub fn centisecond_delays(times: &[f64], speed: f64) -> Result<Vec<u16>> {
    let shown: Vec<f64> = times.iter().map(|t| (t / speed * 100.0).round()).collect();
    let mut delays = Vec::with_capacity(times.len());
    for k in 0..times.len() {
        let d = if k + 1 < times.len() {
            shown[k + 1] - shown[k]
        } else if k > 0 {
            shown[k] - shown[k - 1]
        } else {
            10.0
        };
        if !(0.0..=u16::MAX as f64).contains(&d) {
            bail!("frame {k}: times must increase (a delay of {d} cs)");
        }
        delays.push(d as u16);
    }
    Ok(delays)
}

/// The fixed GIF palette and nearest-colour lookup.
struct Palette {
    colours: Vec<[u8; 3]>,
    flat: Vec<u8>,
}

impl Palette {
    fn new() -> Self {
        let mut colours: Vec<[u8; 3]> = [
            WHITE,
            BLACK,
            SWING_UP,
            BALANCE,
            NO_CONTROLLER,
            RAIL,
            CART_FILL,
            GUIDE,
        ]
        .iter()
        .map(|c| [c.0, c.1, c.2])
        .collect();
        for i in 0..32u32 {
            let v = (i * 255 / 31) as u8;
            colours.push([v, v, v]);
        }
        for r in 0..6u32 {
            for g in 0..6u32 {
                for b in 0..6u32 {
                    if colours.len() < 256 {
                        colours.push([(r * 51) as u8, (g * 51) as u8, (b * 51) as u8]);
                    }
                }
            }
        }
        let flat = colours.iter().flatten().copied().collect();
        Self { colours, flat }
    }

    fn index(&self, cache: &mut HashMap<[u8; 3], u8>, c: [u8; 3]) -> u8 {
        *cache.entry(c).or_insert_with(|| {
            let dist = |p: &[u8; 3]| {
                (0..3)
                    .map(|i| (p[i] as i32 - c[i] as i32).pow(2))
                    .sum::<i32>()
            };
            let best = (0..self.colours.len())
                .min_by_key(|&i| dist(&self.colours[i]))
                .unwrap_or(0);
            best as u8
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::AcrobotConfig;

    #[test]
    fn frames_are_rgb_of_the_requested_size_and_show_the_links_in_the_role_colour() {
        let pose = AcrobotConfig::default().pose(&[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0]);
        let overlay = Overlay {
            time: Some(1.0),
            torque: Some(-3.5),
            controller: Some(InCharge {
                name: "LQR".into(),
                role: Role::Balance,
            }),
            force: false,
        };
        let (w, h) = (120, 100);
        let rgb = render_rgb(&pose, &overlay, w, h).expect("renders");
        assert_eq!(rgb.len(), 3 * 120 * 100);
        // Upright: the middle of the upper link (between pivot and elbow) is the balance colour.
        let scale = 100.0 / (2.3 * pose.reach);
        let y = (50.0 - scale * 0.5).round() as usize;
        let p = 3 * (y * w as usize + 60);
        assert_eq!(&rgb[p..p + 3], &[BALANCE.0, BALANCE.1, BALANCE.2]);
        // Below the pivot there is no link.
        let p = 3 * (80 * w as usize + 60);
        assert_ne!(&rgb[p..p + 3], &[BALANCE.0, BALANCE.1, BALANCE.2]);
    }

    #[test]
    fn delays_play_back_in_real_time_without_drift() {
        let times: Vec<f64> = (0..=30).map(|k| k as f64 * 0.033).collect();
        let d = centisecond_delays(&times, 1.0).expect("increasing");
        let total: u32 = d[..30].iter().map(|&x| x as u32).sum();
        assert_eq!(total, 99, "30 frames of 33 ms are 0.99 s");
        let slow = centisecond_delays(&times, 0.5).expect("increasing");
        let total: u32 = slow[..30].iter().map(|&x| x as u32).sum();
        assert_eq!(total, 198);
        assert!(centisecond_delays(&[0.0, 1.0, 0.5], 1.0).is_err());
    }

    #[test]
    fn bad_sizes_are_refused() {
        let pose = AcrobotConfig::default().pose(&[0.0; 4]);
        assert!(render_rgb(&pose, &Overlay::default(), 0, 100).is_err());
        let mut bad = pose.clone();
        bad.joints[1][0] = f64::NAN;
        assert!(render_rgb(&bad, &Overlay::default(), 100, 100).is_err());
    }
}
