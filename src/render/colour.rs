//! The diverging colour map of signed heights: two straight lines in Oklab
//! (Ottosson 2020, a perceptually uniform space) from a dark blue through a
//! light neutral to a dark red, so equal steps of height are equal steps of
//! seen colour, and lightness alone orders the magnitudes on either side.

/// Oklab lightness at both ends and at zero.
const END_LIGHTNESS: f64 = 0.50;
const MID_LIGHTNESS: f64 = 0.93;
/// Chroma at both ends: the largest for which both lines stay inside sRGB
/// (checked by a test).
const END_CHROMA: f64 = 0.17;
/// Oklab hues (degrees) of the negative and positive ends.
const NEGATIVE_HUE: f64 = 260.0;
const POSITIVE_HUE: f64 = 35.0;

/// 8-bit sRGB.
pub type Rgb = [u8; 3];

/// The colour of `s` in [-1, 1] (clamped): -1 the negative end, 0 the
/// neutral centre, 1 the positive end.
pub fn diverging(s: f64) -> Rgb {
    let lab = diverging_oklab(s);
    let [r, g, b] = oklab_to_linear_srgb(lab);
    [encode(r), encode(g), encode(b)]
}

/// A table of `n` colours from -1 to 1, for the pixel loop.
pub fn diverging_table(n: usize) -> Vec<Rgb> {
    let n = n.max(2);
    (0..n)
        .map(|i| diverging(2.0 * i as f64 / (n - 1) as f64 - 1.0))
        .collect()
}

fn diverging_oklab(s: f64) -> [f64; 3] {
    let s = if s.is_nan() { 0.0 } else { s.clamp(-1.0, 1.0) };
    let t = s.abs();
    let hue = if s < 0.0 { NEGATIVE_HUE } else { POSITIVE_HUE }.to_radians();
    let l = MID_LIGHTNESS + (END_LIGHTNESS - MID_LIGHTNESS) * t;
    let c = END_CHROMA * t;
    [l, c * hue.cos(), c * hue.sin()]
}

/// Oklab to linear sRGB (Ottosson's matrices).
fn oklab_to_linear_srgb([l, a, b]: [f64; 3]) -> [f64; 3] {
    let l_ = l + 0.396_337_777_4 * a + 0.215_803_757_3 * b;
    let m_ = l - 0.105_561_345_8 * a - 0.063_854_172_8 * b;
    let s_ = l - 0.089_484_177_5 * a - 1.291_485_548_0 * b;
    let (l3, m3, s3) = (l_ * l_ * l_, m_ * m_ * m_, s_ * s_ * s_);
    [
        4.076_741_662_1 * l3 - 3.307_711_591_3 * m3 + 0.230_969_929_2 * s3,
        -1.268_438_004_6 * l3 + 2.609_757_401_1 * m3 - 0.341_319_396_5 * s3,
        -0.004_196_086_3 * l3 - 0.703_418_614_7 * m3 + 1.707_614_701_0 * s3,
    ]
}

/// Linear light to the sRGB transfer curve, 8 bits.
fn encode(linear: f64) -> u8 {
    let c = linear.clamp(0.0, 1.0);
    let v = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (v * 255.0).round() as u8
}

/// sRGB (8 bits) back to linear light.
#[cfg(test)]
fn decode(v: u8) -> f64 {
    let c = v as f64 / 255.0;
    if c <= 0.040_45 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// The Oklab coordinates of an 8-bit sRGB colour, for the tests.
#[cfg(test)]
pub(crate) fn oklab_of(c: Rgb) -> [f64; 3] {
    linear_srgb_to_oklab(c.map(decode))
}

/// Linear sRGB to Oklab, for the tests' distances.
#[cfg(test)]
fn linear_srgb_to_oklab([r, g, b]: [f64; 3]) -> [f64; 3] {
    let l = 0.412_221_470_8 * r + 0.536_332_536_3 * g + 0.051_445_992_9 * b;
    let m = 0.211_903_498_2 * r + 0.680_699_545_1 * g + 0.107_396_956_6 * b;
    let s = 0.088_302_461_9 * r + 0.281_718_837_6 * g + 0.629_978_700_5 * b;
    let (l_, m_, s_) = (l.cbrt(), m.cbrt(), s.cbrt());
    [
        0.210_454_255_3 * l_ + 0.793_617_785_0 * m_ - 0.004_072_046_8 * s_,
        1.977_998_495_1 * l_ - 2.428_592_205_0 * m_ + 0.450_593_709_9 * s_,
        0.025_904_037_1 * l_ + 0.782_771_766_2 * m_ - 0.808_675_766_0 * s_,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
    }

    /// Both lines stay inside sRGB, so no entry is clipped (a clipped
    /// colour would break the uniform steps).
    #[test]
    fn the_map_is_inside_srgb() {
        for i in 0..=1000 {
            let s = 2.0 * i as f64 / 1000.0 - 1.0;
            let rgb = oklab_to_linear_srgb(diverging_oklab(s));
            assert!(
                rgb.iter().all(|&c| (-1e-9..=1.0 + 1e-9).contains(&c)),
                "s = {s}: linear sRGB {rgb:?}"
            );
        }
    }

    /// Perceptual uniformity as the 8-bit colours come out: the Oklab
    /// distance between neighbouring entries of a 33-entry table is the
    /// same everywhere (within the 8-bit rounding), and the two halves
    /// are equally long, so +h and -h look equally far from zero.
    #[test]
    fn equal_steps_of_height_are_equal_steps_of_colour() {
        let table = diverging_table(33);
        let lab: Vec<[f64; 3]> = table.iter().map(|&c| oklab_of(c)).collect();
        let steps: Vec<f64> = lab.windows(2).map(|w| distance(w[0], w[1])).collect();
        let mean = steps.iter().sum::<f64>() / steps.len() as f64;
        for (i, s) in steps.iter().enumerate() {
            assert!(
                (s - mean).abs() < 0.1 * mean,
                "step {i}: {s:.5} against a mean of {mean:.5}"
            );
        }
        let half = steps.len() / 2;
        let (neg, pos): (f64, f64) = (steps[..half].iter().sum(), steps[half..].iter().sum());
        assert!((neg - pos).abs() < 0.01 * (neg + pos), "{neg} vs {pos}");
        // Lightness rises to the centre and falls after it.
        for i in 0..half {
            assert!(lab[i + 1][0] >= lab[i][0] - 1e-3, "entry {i}");
            assert!(
                lab[half + i + 1][0] <= lab[half + i][0] + 1e-3,
                "entry {}",
                half + i
            );
        }
        // The centre is neutral, the ends blue and red.
        let mid = table[16];
        assert!(
            mid[0].abs_diff(mid[1]) <= 2 && mid[1].abs_diff(mid[2]) <= 2,
            "{mid:?}"
        );
        assert!(table[0][2] > table[0][0], "{:?}", table[0]);
        assert!(table[32][0] > table[32][2], "{:?}", table[32]);
    }
}
