//! The simulated camera's ground march (`offroad.sim.camera`, steps 1 and 2 of its text): the
//! first ground every pixel's ray meets, marched in the level strip's columns (a running
//! minimum "y-buffer" of the samples' depressions) and solved on each pixel's own ray (the
//! crossing on the segment between two samples, Newton steps within their bracket, and a search
//! along the ray for the few rays still off the ground). In numpy it was a (K, Wv) array of
//! samples, a searchsorted of every pixel and masked passes for the Newton steps; here it is
//! one loop over the strip's columns and their pixels (`offroad bench camera` times it). The
//! arithmetic is the numpy code's, in f32 and in its order, so that both give the same ranges.
//!
//! Per strip column (a level azimuth `tau`, relative to the heading, positive to the right):
//! - the terrain is sampled at the distances [`march_distances`] gives, each sample turned into
//!   the tangent of its depression seen from the camera (clipped to +-[`ZETA_CLIP`]), and their
//!   running minimum kept (nearest first);
//! - the column's pixels (in the strip's order: by descending depression) are walked with a
//!   pointer: a ray of depression `zeta` first passes below the ground at the first sample whose
//!   running minimum is at most `zeta` (none: no ground);
//! - on the segment between that sample and the one before (before the first: the ground under
//!   the rear axle, `mount_height` below the camera) the ray's crossing is the range `t`; where
//!   the ray's height above the terrain there is over `newton_tol`, Newton steps on
//!   `f(t) = o_z + t d_z - h(o_xy + t d_xy)` (slope at most -1e-3), each clipped to the
//!   samples' bracket widened by `bracket`; a ray still off the ground after `newton_steps` is
//!   searched in a window `0.1 + fallback_slack t_hi` wider on both sides (from at least 5 cm),
//!   then from the window's end on to the march's end (`1.02 max_range + 0.5`), by
//!   `first_crossing`. A ray that meets no ground has no return.
//!
//! Heights are [`HeightField::height`]'s: bilinear between sample centres, clamped at the
//! border, as `World.height_at` gives them (`tests/test_camera_ground.py` holds the numpy code
//! this replaced, as the reference it is checked against).

use crate::error::{Error, Result};

/// Depressions (tangents) of the ground samples are clipped to +-this.
pub const ZETA_CLIP: f32 = 100.0;
/// Bisections of a fallback crossing's bracket.
const BISECTIONS: usize = 16;
/// The most ground samples a strip column may take (the range over the smallest step is far
/// fewer for any camera `CameraParams` accepts).
pub const MAX_SAMPLES: usize = 1 << 20;

/// A world's height field: `z` row-major (`rows x cols`, row = y), sample `(i, j)`'s centre at
/// map `((j + 0.5) res + x0, (i + 0.5) res + y0)`; `inv` is `1 / res` and `off` is
/// `(-x0 / res - 0.5, -y0 / res - 0.5)`, so a point's sample coordinates are `x inv + off`.
/// Made by [`HeightField::new`], which checks that every lookup stays inside `z`.
#[derive(Debug)]
pub struct HeightField<'a> {
    z: &'a [f32],
    rows: usize,
    cols: usize,
    inv: f32,
    off: [f32; 2],
    /// The largest sample coordinates a lookup is clamped to: `cols - 1.001`, `rows - 1.001`.
    umax: f32,
    vmax: f32,
}

impl<'a> HeightField<'a> {
    /// The field, checked: at least 2 x 2 samples, `rows * cols` of them, a finite scale.
    pub fn new(z: &'a [f32], rows: usize, cols: usize, inv: f32, off: [f32; 2]) -> Result<Self> {
        if rows < 2 || cols < 2 || rows.checked_mul(cols) != Some(z.len()) {
            return Err(Error::invalid(
                "height",
                "a field of at least 2 x 2 samples, rows * cols of them",
                format!("{} samples for {rows} x {cols}", z.len()),
            ));
        }
        if !(inv.is_finite() && inv > 0.0) {
            return Err(Error::invalid("inv", "a finite positive scale", inv));
        }
        if !off.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid("off", "finite offsets", format!("{off:?}")));
        }
        Ok(HeightField {
            z,
            rows,
            cols,
            inv,
            off,
            umax: (cols as f64 - 1.001) as f32,
            vmax: (rows as f64 - 1.001) as f32,
        })
    }

    /// The bilinear patch's corners at map point (x, y) and the fractions within it: clamped
    /// to the border as numpy's `np.clip(u, 0, cols - 1.001)` does.
    #[inline(always)]
    fn patch(&self, x: f32, y: f32) -> ([f32; 4], f32, f32) {
        let u = (x * self.inv + self.off[0]).max(0.0).min(self.umax);
        let v = (y * self.inv + self.off[1]).max(0.0).min(self.vmax);
        // u, v >= 0: truncation is the floor (and cheaper than floorf where the target has no
        // SSE4.1 rounding); `as` saturates (NaN to 0)
        let (ju, iv) = (u as usize, v as usize);
        let (fu, fv) = (u - ju as f32, v - iv as f32);
        // the min keeps the patch inside the field where `cols - 1.001` rounds up to
        // `cols - 1` in f32 (fields of over 8192 samples a side)
        let j = ju.min(self.cols - 2);
        let i = iv.min(self.rows - 2);
        let k = i * self.cols + j;
        let m = self.cols;
        (
            [self.z[k], self.z[k + 1], self.z[k + m], self.z[k + m + 1]],
            fu,
            fv,
        )
    }

    /// Height at map point (x, y).
    #[inline(always)]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        let ([a, b, c, d], fu, fv) = self.patch(x, y);
        let top = a + (b - a) * fu;
        top + ((c + (d - c) * fu) - top) * fv
    }

    /// Height at (x, y) and its exact gradient (the bilinear patch's) d/dx, d/dy.
    #[inline(always)]
    pub fn height_grad(&self, x: f32, y: f32) -> (f32, f32, f32) {
        let ([a, b, c, d], fu, fv) = self.patch(x, y);
        let top = a + (b - a) * fu;
        let h = top + ((c + (d - c) * fu) - top) * fv;
        let twist = d - c - b + a;
        (
            h,
            ((b - a) + twist * fv) * self.inv,
            ((c - a) + twist * fu) * self.inv,
        )
    }
}

/// The march's numbers (`offroad.sim.camera`'s constants of the same names).
#[derive(Clone, Debug)]
pub struct March {
    /// Samples' spacing: `step_rel` of the distance, within `[step_min, step_max]`, out to
    /// `step_far` metres; `step_rel_far` of the distance beyond.
    pub step_rel: f64,
    pub step_min: f64,
    pub step_max: f64,
    pub step_far: f64,
    pub step_rel_far: f64,
    /// Newton steps at most, and the height residual (metres) a ground point is left with.
    pub newton_steps: usize,
    pub newton_tol: f32,
    /// Metres of slack on the samples' bracket of a pixel's range.
    pub bracket: f32,
    /// The fallback search: its window's relative slack and its steps along the ray.
    pub fallback_slack: f32,
    pub fallback_steps: usize,
}

/// The level strip: its columns' tan azimuths `tau`; per pixel, in the strip's order (by
/// column, then by descending depression; any order is right, that one is fast), its strip
/// column `col`, the tan of its ray's depression `zeta`, the horizontal length `hxy` of its unit
/// ray and the ray's components `a` (along the camera's right axis), `b` (along the heading,
/// horizontal) and `dz`.
pub struct Strip<'a> {
    pub tau: &'a [f64],
    pub col: &'a [i64],
    pub zeta: &'a [f32],
    pub hxy: &'a [f32],
    pub a: &'a [f32],
    pub b: &'a [f32],
    pub dz: &'a [f32],
}

/// Where the camera is: `origin` (map frame), the vehicle's `heading` (radians, CCW from +x),
/// its height above the ground under the rear axle, and the range returns are cut at.
pub struct View {
    pub origin: [f32; 3],
    pub heading: f64,
    pub mount_height: f64,
    pub max_range: f64,
}

/// The pixels that see ground: their positions in the strip's order (ascending), the range to
/// the ground, and their unit rays' map-frame x and y (z is the strip's `dz`).
#[derive(Debug, Default, PartialEq)]
pub struct GroundHits {
    pub pos: Vec<i64>,
    pub t: Vec<f32>,
    pub dx: Vec<f32>,
    pub dy: Vec<f32>,
}

/// Distances of the ground samples along a strip column, from `near` to past `far` (the first
/// at or beyond it is the last), in f64 and then rounded to f32 as the numpy code did.
pub fn march_distances(near: f64, far: f64, m: &March) -> Result<Vec<f32>> {
    let steps = [
        m.step_rel,
        m.step_min,
        m.step_max,
        m.step_far,
        m.step_rel_far,
    ];
    if !steps.iter().all(|v| v.is_finite() && *v > 0.0) || m.step_min > m.step_max {
        return Err(Error::invalid(
            "march",
            "finite positive steps, step_min <= step_max",
            format!("{steps:?}"),
        ));
    }
    if !(near.is_finite() && near > 0.0 && far.is_finite()) {
        return Err(Error::invalid(
            "near",
            "a finite positive start and a finite end",
            format!("{near}, {far}"),
        ));
    }
    let mut out = vec![near as f32];
    let mut r = near;
    while r < far {
        let step = if r < m.step_far {
            (m.step_rel * r).max(m.step_min).min(m.step_max)
        } else {
            m.step_rel_far * r
        };
        r += step;
        out.push(r as f32);
        if out.len() > MAX_SAMPLES {
            return Err(Error::invalid(
                "march",
                format!("at most {MAX_SAMPLES} samples a strip column"),
                format!("steps from {near} m to {far} m"),
            ));
        }
    }
    Ok(out)
}

/// One pixel's ray from the camera.
struct Ray {
    o: [f32; 3],
    d: [f32; 3],
}

impl Ray {
    /// The ray's height above the terrain at range t.
    #[inline]
    fn residual(&self, field: &HeightField<'_>, t: f32) -> f32 {
        let zh = field.height(self.o[0] + t * self.d[0], self.o[1] + t * self.d[1]);
        self.o[2] + t * self.d[2] - zh
    }

    /// One Newton step from t, kept within [lo, hi].
    #[inline]
    fn newton(&self, field: &HeightField<'_>, t: f32, lo: f32, hi: f32) -> f32 {
        let [dx, dy, dz] = self.d;
        let (zh, hx, hy) = field.height_grad(self.o[0] + t * dx, self.o[1] + t * dy);
        // the ray enters the ground from above
        let fp = (dz - (hx * dx + hy * dy)).min(-1e-3);
        let t_new = t - (self.o[2] + t * dz - zh) / fp;
        t_new.max(lo).min(hi)
    }
}

/// The fractions of a fallback window its steps sample: numpy's `linspace(0, 1, n)` in f32.
fn fractions(n: usize) -> Vec<f32> {
    let step = 1.0 / (n as f64 - 1.0);
    let mut out: Vec<f32> = (0..n).map(|i| (i as f64 * step) as f32).collect();
    if let Some(last) = out.last_mut() {
        *last = 1.0;
    }
    out
}

/// The first range in [lo, hi] where `ray` passes below the ground, sampled at `lo + (hi - lo)
/// frac` and bisected between the last sample above and the first below; inf where there is
/// none, or where the ray is below the ground already at `lo`.
fn first_crossing(field: &HeightField<'_>, ray: &Ray, lo: f32, hi: f32, frac: &[f32]) -> f32 {
    let above = |t: f32| ray.residual(field, t) > 0.0;
    let span = hi - lo;
    let at = |j: usize| lo + span * frac[j];
    if frac.is_empty() || !above(at(0)) {
        return f32::INFINITY;
    }
    let Some(first) = (1..frac.len()).find(|&j| !above(at(j))) else {
        return f32::INFINITY;
    };
    let (mut a, mut b) = (at(first - 1), at(first));
    for _ in 0..BISECTIONS {
        let mid = 0.5 * (a + b);
        if above(mid) {
            a = mid;
        } else {
            b = mid;
        }
    }
    0.5 * (a + b)
}

/// The ground every pixel of `strip` sees first from `view`, if any within the range (and a
/// little beyond).
pub fn ground(
    field: &HeightField<'_>,
    strip: &Strip<'_>,
    view: &View,
    march: &March,
) -> Result<GroundHits> {
    let n = strip.col.len();
    let lens = [
        strip.zeta.len(),
        strip.hxy.len(),
        strip.a.len(),
        strip.b.len(),
        strip.dz.len(),
    ];
    if lens.iter().any(|&l| l != n) {
        return Err(Error::invalid(
            "strip",
            format!("{n} values in every pixel array, as col has"),
            format!("{lens:?}"),
        ));
    }
    let wv = strip.tau.len();
    if let Some(&c) = strip.col.iter().find(|&&c| c < 0 || c as usize >= wv) {
        return Err(Error::invalid("col", format!("strip columns 0..{wv}"), c));
    }
    if let Some(&t) = strip.tau.iter().find(|t| !t.is_finite()) {
        return Err(Error::invalid("tau", "finite tan azimuths", t));
    }
    let finite = view.origin.iter().all(|v| v.is_finite())
        && view.heading.is_finite()
        && view.mount_height.is_finite();
    if !finite {
        return Err(Error::invalid(
            "view",
            "a finite origin, heading and mount height",
            format!("{:?}, {}, {}", view.origin, view.heading, view.mount_height),
        ));
    }
    if !(view.max_range.is_finite() && view.max_range > 0.0) {
        return Err(Error::invalid(
            "max_range",
            "a finite positive range",
            view.max_range,
        ));
    }
    if march.fallback_steps < 2 {
        return Err(Error::invalid(
            "fallback_steps",
            "at least 2",
            march.fallback_steps,
        ));
    }

    let zeta_max = strip.zeta.iter().fold(f32::NEG_INFINITY, |m, &z| m.max(z)) as f64;
    let near = if zeta_max > 0.0 {
        0.25f64.max(0.6 * view.mount_height / zeta_max)
    } else {
        0.25
    };
    let far = view.max_range * 1.02 + 0.5;
    let rho = march_distances(near, far, march)?;
    let kn = rho.len();
    let inv_rho: Vec<f32> = rho.iter().map(|&r| 1.0 / r).collect();
    let frac = fractions(march.fallback_steps);
    let far32 = far as f32;

    let (ch, sh) = (view.heading.cos(), view.heading.sin());
    let (ch32, sh32) = (ch as f32, sh as f32);
    let [ox, oy, oz] = view.origin;
    let ground_z = oz - view.mount_height as f32;
    let tol = march.newton_tol;

    let mut out = GroundHits::default();
    let mut sz = vec![0.0f32; kn];
    let mut run_min = vec![0.0f32; kn];
    let mut p = 0;
    while p < n {
        // the run of pixels in this strip column
        let c = strip.col[p];
        let end = (p..n).find(|&q| strip.col[q] != c).unwrap_or(n);
        let tau = strip.tau[c as usize];
        let inv = 1.0 / (1.0 + tau * tau).sqrt();
        let cx = ((ch + tau * sh) * inv) as f32;
        let cy = ((sh - tau * ch) * inv) as f32;
        let mut low = f32::INFINITY;
        for k in 0..kn {
            let r = rho[k];
            let h = field.height(r * cx + ox, r * cy + oy);
            sz[k] = h;
            let z = ((oz - h) * inv_rho[k]).clamp(-ZETA_CLIP, ZETA_CLIP);
            low = low.min(z);
            run_min[k] = low;
        }
        let mut k = 0;
        for q in p..end {
            let zp = strip.zeta[q];
            // the first sample whose running minimum is at most zp (the minima do not
            // increase: forward while above it, back while the one before is not)
            while k < kn && run_min[k] > zp {
                k += 1;
            }
            while k > 0 && run_min[k - 1] <= zp {
                k -= 1;
            }
            if k == kn {
                continue;
            }
            let (rho_a, za) = (rho[k], sz[k]);
            let (rho_b, zb) = if k > 0 {
                (rho[k - 1], sz[k - 1])
            } else {
                (0.0, ground_z)
            };
            // where the ray's height above the segment changes sign
            let fb = oz - zb - zp * rho_b;
            let fa = oz - za - zp * rho_a;
            let den = fb - fa;
            let alpha = if den > 1e-9 {
                (fb / den).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let ih = 1.0 / strip.hxy[q];
            let mut t = (rho_b + alpha * (rho_a - rho_b)) * ih;
            let t_lo = (rho_b * ih - march.bracket).max(0.0);
            let t_hi = rho_a * ih + march.bracket;
            let (ga, gb) = (strip.a[q], strip.b[q]);
            let ray = Ray {
                o: [ox, oy, oz],
                d: [sh32 * ga + ch32 * gb, sh32 * gb - ch32 * ga, strip.dz[q]],
            };
            let mut off = ray.residual(field, t).abs() > tol;
            let mut steps = 0;
            while off && steps < march.newton_steps {
                t = ray.newton(field, t, t_lo, t_hi);
                off = ray.residual(field, t).abs() > tol;
                steps += 1;
            }
            if off {
                // still off the ground: search a wider window along the ray, then beyond
                let slack = 0.1 + march.fallback_slack * t_hi;
                let lo = (t_lo - slack).max(0.05);
                let hi = t_hi + slack;
                t = first_crossing(field, &ray, lo, hi, &frac);
                if !t.is_finite() {
                    t = first_crossing(field, &ray, hi, far32, &frac);
                }
            }
            if t.is_finite() {
                out.pos.push(q as i64);
                out.t.push(t);
                out.dx.push(ray.d[0]);
                out.dy.push(ray.d[1]);
            }
        }
        p = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn march() -> March {
        March {
            step_rel: 0.015,
            step_min: 0.04,
            step_max: 0.2,
            step_far: 20.0,
            step_rel_far: 0.01,
            newton_steps: 5,
            newton_tol: 0.001,
            bracket: 0.05,
            fallback_slack: 0.05,
            fallback_steps: 64,
        }
    }

    /// A field of `n x n` samples 0.2 m apart from (-10, -10), heights `f(x, y)` at the centres.
    fn field_of(n: usize, f: impl Fn(f32, f32) -> f32) -> Vec<f32> {
        let mut z = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                z.push(f(
                    (j as f32 + 0.5) * 0.2 - 10.0,
                    (i as f32 + 0.5) * 0.2 - 10.0,
                ));
            }
        }
        z
    }

    fn field(z: &[f32], n: usize) -> HeightField<'_> {
        HeightField::new(z, n, n, 5.0, [10.0 / 0.2 - 0.5, 10.0 / 0.2 - 0.5]).unwrap()
    }

    /// A one-column strip straight ahead, pixels of the given depressions (tan), descending.
    struct Column {
        col: Vec<i64>,
        zeta: Vec<f32>,
        hxy: Vec<f32>,
        a: Vec<f32>,
        b: Vec<f32>,
        dz: Vec<f32>,
    }

    fn column(zetas: &[f32]) -> Column {
        let hxy: Vec<f32> = zetas.iter().map(|z| 1.0 / (1.0 + z * z).sqrt()).collect();
        Column {
            col: vec![0; zetas.len()],
            zeta: zetas.to_vec(),
            a: vec![0.0; zetas.len()],
            b: hxy.clone(),
            dz: zetas.iter().zip(&hxy).map(|(z, h)| -z * h).collect(),
            hxy,
        }
    }

    fn run(field: &HeightField<'_>, c: &Column, heading: f64) -> GroundHits {
        let strip = Strip {
            tau: &[0.0],
            col: &c.col,
            zeta: &c.zeta,
            hxy: &c.hxy,
            a: &c.a,
            b: &c.b,
            dz: &c.dz,
        };
        let view = View {
            origin: [0.0, 0.0, 1.8],
            heading,
            mount_height: 1.8,
            max_range: 40.0,
        };
        ground(field, &strip, &view, &march()).unwrap()
    }

    #[test]
    fn on_flat_ground_a_ray_of_depression_zeta_meets_it_at_h_over_zeta() {
        let n = 400;
        let z = field_of(n, |_, _| 0.0);
        let f = field(&z, n);
        let zetas = [1.0f32, 0.5, 0.2, 0.1, 0.05, 0.01, -0.1];
        let hits = run(&f, &column(&zetas), 0.3);
        // 1.8 / 0.01 = 180 m is past the range (and -0.1 looks up): no ground
        assert_eq!(hits.pos, vec![0, 1, 2, 3, 4]);
        for (&q, &t) in hits.pos.iter().zip(&hits.t) {
            let zeta = zetas[q as usize];
            let want = 1.8 / zeta * (1.0 + zeta * zeta).sqrt(); // along the ray
            assert!((t - want).abs() < 1e-4 * want, "zeta {zeta}: {t} vs {want}");
        }
    }

    #[test]
    fn on_a_slope_the_point_lies_on_the_terrain() {
        let n = 400;
        let z = field_of(n, |x, y| 0.08 * x - 0.03 * y + 0.05 * (x * 0.7).sin());
        let f = field(&z, n);
        let zetas: Vec<f32> = (0..200).map(|i| 1.2 - i as f32 * 0.006).collect();
        let heading = 0.4f64;
        let hits = run(&f, &column(&zetas), heading);
        assert!(hits.pos.len() > 150, "{}", hits.pos.len());
        let c = column(&zetas);
        for (i, &q) in hits.pos.iter().enumerate() {
            let t = hits.t[i];
            let (x, y) = (t * hits.dx[i], t * hits.dy[i]);
            let pz = 1.8 + t * c.dz[q as usize];
            assert!(
                (pz - f.height(x, y)).abs() <= 1e-3 + 1e-5,
                "pixel {q}: {pz}"
            );
            // the ray is the pixel's, turned to the heading
            let h = c.hxy[q as usize];
            assert!((hits.dx[i] - h * heading.cos() as f32).abs() < 1e-6);
        }
    }

    #[test]
    fn a_ray_that_grazes_a_crest_is_found_beyond_it() {
        // a ridge 10 m ahead, 0.3 m high and 0.4 m wide, on flat ground; the ray just over
        // its top meets the flat ground behind it
        let n = 400;
        let ridge = |x: f32, _y: f32| (0.3 - 1.5 * (x - 10.0).abs()).max(0.0);
        let z = field_of(n, ridge);
        let f = field(&z, n);
        let top = (1.8 - 0.3) / 10.0;
        let zetas = [top + 0.01, top - 0.002];
        let hits = run(&f, &column(&zetas), 0.0);
        assert_eq!(hits.pos.len(), 2);
        for (i, &q) in hits.pos.iter().enumerate() {
            let zeta = zetas[q as usize];
            let t = hits.t[i];
            let pz = 1.8 - t * zeta / (1.0 + zeta * zeta).sqrt();
            assert!((pz - f.height(t * hits.dx[i], 0.0)).abs() <= 1.01e-3);
        }
        let beyond = hits.t[1] * hits.dx[1];
        assert!(beyond > 10.2, "{beyond}");
    }

    #[test]
    fn a_column_in_any_order_gives_the_same_hits() {
        // the pointer walks back as well as forward: the strip's order is only the fast one
        let n = 400;
        let z = field_of(n, |x, y| 0.1 * x + 0.2 * (y * 0.9).sin());
        let f = field(&z, n);
        let zetas: Vec<f32> = (0..120).map(|i| 0.9 - i as f32 * 0.008).collect();
        let sorted = run(&f, &column(&zetas), 1.1);
        let shuffled: Vec<f32> = (0..120).map(|i| zetas[(i * 7) % 120]).collect();
        let mixed = run(&f, &column(&shuffled), 1.1);
        assert_eq!(sorted.pos.len(), mixed.pos.len());
        for (i, &q) in mixed.pos.iter().enumerate() {
            let k = sorted
                .pos
                .iter()
                .position(|&p| p as usize == (q as usize * 7) % 120)
                .unwrap();
            assert_eq!(mixed.t[i], sorted.t[k]);
        }
    }

    #[test]
    fn the_march_steps_grow_with_the_distance() {
        let rho = march_distances(0.25, 41.3, &march()).unwrap();
        assert_eq!(rho[0], 0.25);
        assert!(*rho.last().unwrap() >= 41.3 && rho[rho.len() - 2] < 41.3);
        assert!((rho[1] - 0.29).abs() < 1e-6); // at least 4 cm
        let far = rho.iter().position(|&r| r > 25.0).unwrap();
        assert!((rho[far + 1] / rho[far] - 1.01).abs() < 1e-5); // 1 % beyond 20 m
        assert!(200 < rho.len() && rho.len() < 300, "{}", rho.len());
    }

    #[test]
    fn bad_input_is_an_error_naming_the_argument() {
        let z = [0.0f32; 4];
        assert!(HeightField::new(&z, 2, 3, 5.0, [0.0, 0.0])
            .unwrap_err()
            .to_string()
            .contains("height"));
        assert!(HeightField::new(&z[..1], 1, 1, 5.0, [0.0, 0.0]).is_err());
        assert!(HeightField::new(&z, 2, 2, f32::NAN, [0.0, 0.0])
            .unwrap_err()
            .to_string()
            .contains("inv"));
        let f = HeightField::new(&z, 2, 2, 5.0, [0.0, 0.0]).unwrap();
        let c = column(&[0.5, 0.2]);
        let view = View {
            origin: [0.0, 0.0, 1.8],
            heading: 0.0,
            mount_height: 1.8,
            max_range: 40.0,
        };
        let strip = |col: &'static [i64], zeta: &[f32]| {
            ground(
                &f,
                &Strip {
                    tau: &[0.0],
                    col,
                    zeta,
                    hxy: &c.hxy,
                    a: &c.a,
                    b: &c.b,
                    dz: &c.dz,
                },
                &view,
                &march(),
            )
        };
        assert!(strip(&[0, 0], &c.zeta).is_ok());
        assert!(strip(&[0, 1], &c.zeta)
            .unwrap_err()
            .to_string()
            .contains("col"));
        assert!(strip(&[0, 0], &c.zeta[..1])
            .unwrap_err()
            .to_string()
            .contains("strip"));
        let bad = March {
            step_min: 0.0,
            ..march()
        };
        assert!(march_distances(0.25, 40.0, &bad)
            .unwrap_err()
            .to_string()
            .contains("march"));
    }
}
