//! The simulated camera's colour step (`offroad.sim.camera`, step 4 of its text): every return
//! (a pixel that sees ground or an object) textured, shaded and hazed over the sky, in one
//! pass. In numpy it was a dozen full-frame passes, about 15 ms a 640 x 360 frame; here it is
//! one loop over the returns. The arithmetic is the numpy code's, in f32 and in its order, so
//! that both give the same image.
//!
//! Per return, with its surface class `c`, range `t`, hit point `p` and normal `n`:
//! - the texture (a periodic `size x size` u8 field, `value / 32 - 4` of zero mean), nearest
//!   texel, at two scales: `fine` at `(p.x + 0.6 p.z, p.y - 0.6 p.z)` and `coarse` at
//!   `(p.y - 0.6 p.z + 37, p.x + 0.6 p.z - 11)`;
//! - the look: `bare` where patchy grass has `coarse + 0.35 fine < -0.35` (dirt showing
//!   through), `bark` on trunks, else the class;
//! - `gain = (1 + fine_amp fine fade + coarse_amp coarse) * shade * (1 - haze)`, with
//!   `fade = clip(1 - t / 25, 0.15, 1)`, Lambert `shade` under the sun normalised to 1 on level
//!   ground, and `haze = max(t / (t + haze_range), clip((t / max_range - 0.75) 4, 0, 1))`;
//! - each channel `base[look] gain + haze_colour haze`, clipped to 0..255 and truncated.

use crate::error::{Error, Result};

/// Looks (classes, then bare dirt and bark) the tables hold.
pub const LOOKS: usize = 12;

/// The colour model: per look, its base colour and texture strengths; the lighting and haze.
#[derive(Clone, Debug)]
pub struct Shading {
    pub base: [[f32; LOOKS]; 3],
    pub fine_amp: [f32; LOOKS],
    pub coarse_amp: [f32; LOOKS],
    /// Texels a metre of the two texture scales.
    pub fine_scale: f32,
    pub coarse_scale: f32,
    pub sun: [f32; 3],
    pub ambient: f32,
    pub diffuse: f32,
    pub haze: [f32; 3],
    pub haze_range: f32,
    pub max_range: f32,
    /// The looks of bare dirt (in patchy grass), of bark, and patchy grass's class.
    pub bare: u8,
    pub bark: u8,
    pub patchy: u8,
}

/// The returns to colour: flat pixel `index`, surface `class`, whether on a `trunk`, range `t`,
/// hit point and unit normal (map frame).
pub struct Returns<'a> {
    pub index: &'a [i64],
    pub class: &'a [u8],
    pub trunk: &'a [bool],
    pub t: &'a [f32],
    pub point: [&'a [f32]; 3],
    pub normal: [&'a [f32]; 3],
}

/// Colours `returns` into `image` (row-major RGB, `pixels * 3` bytes, the sky already there)
/// from `texture` (`size x size`, row-major).
pub fn shade(
    image: &mut [u8],
    texture: &[u8],
    size: usize,
    model: &Shading,
    returns: &Returns<'_>,
) -> Result<()> {
    let n = returns.index.len();
    let lens = [
        returns.class.len(),
        returns.trunk.len(),
        returns.t.len(),
        returns.point[0].len(),
        returns.point[1].len(),
        returns.point[2].len(),
        returns.normal[0].len(),
        returns.normal[1].len(),
        returns.normal[2].len(),
    ];
    if lens.iter().any(|&l| l != n) {
        return Err(Error::invalid(
            "returns",
            format!("{n} values in every array, as index has"),
            format!("{lens:?}"),
        ));
    }
    if size == 0 || texture.len() != size * size {
        return Err(Error::invalid(
            "texture",
            "a square texture of at least one texel",
            format!("{} texels for side {size}", texture.len()),
        ));
    }
    if !image.len().is_multiple_of(3) {
        return Err(Error::invalid(
            "image",
            "RGB pixels (a multiple of 3 bytes)",
            image.len(),
        ));
    }
    let pixels = image.len() / 3;
    if let Some(&k) = returns
        .index
        .iter()
        .find(|&&k| k < 0 || k as usize >= pixels)
    {
        return Err(Error::invalid("index", format!("pixels 0..{pixels}"), k));
    }
    if let Some(&c) = returns.class.iter().find(|&&c| c as usize >= LOOKS) {
        return Err(Error::invalid("class", format!("classes 0..{LOOKS}"), c));
    }
    for (arg, v) in [("bare", model.bare), ("bark", model.bark)] {
        if v as usize >= LOOKS {
            return Err(Error::invalid(arg, format!("a look 0..{LOOKS}"), v));
        }
    }
    let m = model;
    let texel = |x: f32, y: f32, scale: f32| -> f32 {
        // cv2.remap's nearest texel (coordinates rounded half to even), wrapped.
        let wrap = |v: f32| -> usize {
            let r = (v * scale).round_ties_even();
            let r = if r.is_finite() { r as i64 } else { 0 };
            r.rem_euclid(size as i64) as usize
        };
        let v = texture[wrap(y) * size + wrap(x)];
        f32::from(v) * (1.0 / 32.0) - 4.0
    };
    let level = 1.0 / (m.ambient + m.diffuse * m.sun[2]);
    let inv_range = 1.0 / m.max_range;
    for k in 0..n {
        let (px, py, pz) = (
            returns.point[0][k],
            returns.point[1][k],
            returns.point[2][k],
        );
        let t = returns.t[k];
        let (tx, ty) = (px + 0.6 * pz, py - 0.6 * pz);
        let fine = texel(tx, ty, m.fine_scale);
        let coarse = texel(ty + 37.0, tx - 11.0, m.coarse_scale);
        let class = returns.class[k];
        let mut look = class;
        if class == m.patchy && coarse + 0.35 * fine < -0.35 {
            look = m.bare;
        }
        if returns.trunk[k] {
            look = m.bark;
        }
        let look = look as usize;
        let fade = (1.0 - t * (1.0 / 25.0)).clamp(0.15, 1.0);
        let tex = 1.0 + m.fine_amp[look] * fine * fade + m.coarse_amp[look] * coarse;
        let (nx, ny, nz) = (
            returns.normal[0][k],
            returns.normal[1][k],
            returns.normal[2][k],
        );
        let lambert = (nx * m.sun[0] + ny * m.sun[1] + nz * m.sun[2]).max(0.0);
        let shade = (m.ambient + m.diffuse * lambert) * level;
        let mut haze = t / (t + m.haze_range);
        let edge = ((t * inv_range - 0.75) * 4.0).clamp(0.0, 1.0);
        haze = haze.max(edge);
        let gain = tex * shade * (1.0 - haze);
        let at = returns.index[k] as usize * 3;
        for ch in 0..3 {
            let col = m.base[ch][look] * gain + m.haze[ch] * haze;
            image[at + ch] = col.clamp(0.0, 255.0) as u8;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Shading {
        let mut base = [[0.0; LOOKS]; 3];
        for (ch, row) in base.iter_mut().enumerate() {
            for (look, v) in row.iter_mut().enumerate() {
                *v = 50.0 + 10.0 * look as f32 + ch as f32;
            }
        }
        Shading {
            base,
            fine_amp: [0.2; LOOKS],
            coarse_amp: [0.1; LOOKS],
            fine_scale: 40.0,
            coarse_scale: 1.0 / 0.35,
            sun: [0.0, 0.0, 1.0],
            ambient: 0.4,
            diffuse: 0.6,
            haze: [170.0, 180.0, 185.0],
            haze_range: 90.0,
            max_range: 60.0,
            bare: 10,
            bark: 11,
            patchy: 3,
        }
    }

    #[test]
    fn a_flat_untextured_return_near_by_gets_its_base_colour() {
        let texture = vec![128u8; 16]; // 128 / 32 - 4 = 0: no texture
        let mut image = vec![7u8; 6];
        let (z, one) = ([0.0f32], [1.0f32]);
        let r = Returns {
            index: &[1],
            class: &[2],
            trunk: &[false],
            t: &[1e-6],
            point: [&z, &z, &z],
            normal: [&z, &z, &one],
        };
        shade(&mut image, &texture, 4, &model(), &r).unwrap();
        assert_eq!(&image[..3], &[7, 7, 7]); // the sky pixel is left alone
        assert_eq!(&image[3..], &[70, 71, 72]); // the base colour: no haze this near
                                                // far away, all haze
        let far = Returns { t: &[1e4], ..r };
        shade(&mut image, &texture, 4, &model(), &far).unwrap();
        assert_eq!(&image[3..], &[170, 180, 185]);
    }

    #[test]
    fn bad_input_is_an_error_naming_the_argument() {
        let texture = vec![128u8; 16];
        let mut image = vec![0u8; 6];
        let z = [0.0f32];
        let r = Returns {
            index: &[2],
            class: &[2],
            trunk: &[false],
            t: &z,
            point: [&z, &z, &z],
            normal: [&z, &z, &z],
        };
        let err = shade(&mut image, &texture, 4, &model(), &r).unwrap_err();
        assert!(err.to_string().contains("index"), "{err}");
        let r2 = Returns {
            index: &[0],
            class: &[12],
            ..r
        };
        assert!(shade(&mut image, &texture, 4, &model(), &r2)
            .unwrap_err()
            .to_string()
            .contains("class"));
        let r3 = Returns {
            index: &[0, 1],
            ..r2
        };
        assert!(shade(&mut image, &texture, 4, &model(), &r3)
            .unwrap_err()
            .to_string()
            .contains("returns"));
        assert!(shade(
            &mut image,
            &texture[..15],
            4,
            &model(),
            &Returns {
                index: &[0],
                class: &[2],
                ..r3
            }
        )
        .unwrap_err()
        .to_string()
        .contains("texture"));
    }
}
