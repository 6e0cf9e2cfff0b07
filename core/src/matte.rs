//! The person mask S: clean-plate difference fused with the person-segmentation probability, then cleaned up
//! (one connected person, no holes).
//!
//! Fusion is a sum of log-odds. The difference term is strongly positive where the photo departs from the plate by
//! more than sensor noise (the subject is there), mildly negative where it matches (a person can match the
//! backdrop's colour, so a match is weak evidence); the segmentation term decides where the difference cannot.

use image::RgbImage;

#[derive(Clone, Debug, PartialEq)]
pub struct PersonMask {
    pub width: u32,
    pub height: u32,
    pub inside: Vec<bool>,
}

/// Photo-minus-plate distance (sRGB levels, Euclidean over channels) above which sensor noise is ruled out.
pub const NOISE_LEVELS: f32 = 8.0;

/// Log-odds of "person" from the photo/plate difference, per pixel: positive where the photo departs from the
/// plate by more than sensor noise (about 1.5 levels per channel), a few levels either side of that deciding.
pub fn plate_difference_log_odds(photo: &RgbImage, plate: &RgbImage) -> Vec<f32> {
    photo
        .pixels()
        .zip(plate.pixels())
        .map(|(a, b)| {
            let d = (0..3).map(|k| (a.0[k] as f32 - b.0[k] as f32).powi(2)).sum::<f32>().sqrt();
            // Beyond a few levels past the noise, a difference is near-certain: something stands in front of
            // the plate, and in the booth that is the guest, whatever the segmentation thinks.
            ((d - NOISE_LEVELS) * 1.5).clamp(-3.0, 12.0)
        })
        .collect()
}

/// Log-odds of a probability, clamped so that no single source is ever certain.
pub fn log_odds(p: f32) -> f32 {
    let p = p.clamp(0.02, 0.98);
    (p / (1.0 - p)).ln()
}

/// The segmentation's log-odds are scaled so that they never outweigh a pixel that matches the clean plate
/// (log-odds -3): a model seeing the photo at 256x256 bridges gaps between arm and body that the plate shows open.
const SEGMENTATION_CERTAINTY: f32 = 0.7;

/// A segmentation model's person probability resized to the image, and how coarse it really is.
pub struct Segmentation<'a> {
    pub probability: &'a [f32],
    /// Size in image pixels of one cell of the model's output (its outline is uncertain by about that much).
    pub cell_px: f32,
}

impl Segmentation<'_> {
    /// Log-odds per pixel, faded to nothing within two cells of the model's own outline: upsampled from a coarse
    /// grid, its outline is blurred, while its interior is trustworthy (it can tell a person from a backdrop of
    /// the same colour).
    pub fn log_odds(&self, width: u32, height: u32) -> Vec<f32> {
        let person: Vec<bool> = self.probability.iter().map(|&p| p > 0.5).collect();
        let background: Vec<bool> = person.iter().map(|&p| !p).collect();
        let to_background = distance_to(&background, width, height);
        let to_person = distance_to(&person, width, height);
        let margin = 2.0 * self.cell_px.max(1.0);
        self.probability
            .iter()
            .enumerate()
            .map(|(i, &p)| {
                SEGMENTATION_CERTAINTY * log_odds(p) * (to_background[i].max(to_person[i]) / margin).min(1.0)
            })
            .collect()
    }
}

impl PersonMask {
    /// Fuses any of: the plate-difference log-odds and the segmentation (both per pixel, image size).
    pub fn fuse(
        width: u32,
        height: u32,
        difference_log_odds: Option<&[f32]>,
        segmentation: Option<&Segmentation>,
    ) -> PersonMask {
        let n = (width * height) as usize;
        let segmentation = segmentation.map(|s| s.log_odds(width, height));
        let inside = (0..n)
            .map(|i| {
                let mut l = 0.0;
                if let Some(d) = difference_log_odds {
                    l += d[i];
                }
                if let Some(s) = &segmentation {
                    l += s[i];
                }
                l > 0.0
            })
            .collect();
        let mut mask = PersonMask { width, height, inside };
        mask.keep_largest_component();
        mask.fill_holes();
        mask
    }

    pub fn area(&self) -> usize {
        self.inside.iter().filter(|&&m| m).count()
    }

    /// Intersection over union with another mask of the same size.
    pub fn iou(&self, other: &[bool]) -> f32 {
        let (mut inter, mut union) = (0usize, 0usize);
        for (&a, &b) in self.inside.iter().zip(other) {
            inter += (a && b) as usize;
            union += (a || b) as usize;
        }
        if union == 0 { 1.0 } else { inter as f32 / union as f32 }
    }

    /// A booth holds one guest: everything not connected to the largest blob is noise.
    fn keep_largest_component(&mut self) {
        let labels = components(&self.inside, self.width, self.height, true);
        let mut sizes = vec![0usize; labels.count];
        for &l in &labels.label {
            if l != usize::MAX {
                sizes[l] += 1;
            }
        }
        if let Some(largest) = (0..sizes.len()).max_by_key(|&l| sizes[l]) {
            for (m, &l) in self.inside.iter_mut().zip(&labels.label) {
                *m = l == largest;
            }
        }
    }

    /// Background regions that do not reach the image border are holes in the person.
    fn fill_holes(&mut self) {
        let labels = components(&self.inside, self.width, self.height, false);
        let mut reaches_border = vec![false; labels.count];
        let (w, h) = (self.width as usize, self.height as usize);
        for y in 0..h {
            for x in 0..w {
                if (x == 0 || y == 0 || x == w - 1 || y == h - 1)
                    && let Some(r) = reaches_border.get_mut(labels.label[y * w + x])
                {
                    *r = true;
                }
            }
        }
        for (m, &l) in self.inside.iter_mut().zip(&labels.label) {
            if l != usize::MAX && !reaches_border[l] {
                *m = true;
            }
        }
    }
}

struct Components {
    /// Component of each pixel of the selected value, usize::MAX for the others.
    label: Vec<usize>,
    count: usize,
}

/// 4-connected components of the pixels equal to `value`.
fn components(mask: &[bool], width: u32, height: u32, value: bool) -> Components {
    let (w, h) = (width as usize, height as usize);
    let mut label = vec![usize::MAX; w * h];
    let mut count = 0;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if mask[start] != value || label[start] != usize::MAX {
            continue;
        }
        label[start] = count;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < w).then(|| i + 1),
                (y > 0).then(|| i - w),
                (y + 1 < h).then(|| i + w),
            ];
            for j in neighbours.into_iter().flatten() {
                if mask[j] == value && label[j] == usize::MAX {
                    label[j] = count;
                    stack.push(j);
                }
            }
        }
        count += 1;
    }
    Components { label, count }
}

/// Exact Euclidean distance (pixels) from every pixel to the nearest set pixel (0 on them).
pub fn distance_to(set: &[bool], width: u32, height: u32) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let big = ((w * w + h * h) as f32) * 4.0;
    let mut f: Vec<f32> = set.iter().map(|&m| if m { 0.0 } else { big }).collect();
    // Squared distance transform by lower envelopes of parabolas, columns then rows.
    let mut line = Vec::new();
    for x in 0..w {
        line.clear();
        line.extend((0..h).map(|y| f[y * w + x]));
        let d = parabola_envelope(&line);
        for y in 0..h {
            f[y * w + x] = d[y];
        }
    }
    for y in 0..h {
        let d = parabola_envelope(&f[y * w..(y + 1) * w]);
        f[y * w..(y + 1) * w].copy_from_slice(&d);
    }
    f.into_iter().map(f32::sqrt).collect()
}

fn parabola_envelope(f: &[f32]) -> Vec<f32> {
    let n = f.len();
    let mut v = vec![0usize; n];
    let mut z = vec![0.0f32; n + 1];
    let mut k = 0;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: the new parabola dominates from the start.
                v[0] = q;
                z[1] = f32::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
            break;
        }
    }
    let mut out = vec![0.0; n];
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        *o = (q as f32 - p as f32).powi(2) + f[p];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_mask_is_euclidean() {
        let (w, h) = (9u32, 7u32);
        let mut inside = vec![false; 63];
        inside[3 * 9 + 4] = true;
        let d = distance_to(&inside, w, h);
        for y in 0..7 {
            for x in 0..9 {
                let expected = ((x as f32 - 4.0).powi(2) + (y as f32 - 3.0).powi(2)).sqrt();
                assert!((d[y * 9 + x] - expected).abs() < 1e-5, "({x},{y}) {} vs {expected}", d[y * 9 + x]);
            }
        }
    }

    #[test]
    fn distance_to_mask_matches_brute_force_on_a_random_mask() {
        let (w, h) = (23u32, 17u32);
        let mut rng = crate::rng::SplitMix64::new(3);
        let inside: Vec<bool> = (0..w * h).map(|_| rng.next_f32() < 0.05).collect();
        let d = distance_to(&inside, w, h);
        for i in 0..(w * h) as usize {
            let (x, y) = ((i % 23) as f32, (i / 23) as f32);
            let brute = (0..(w * h) as usize)
                .filter(|&j| inside[j])
                .map(|j| ((x - (j % 23) as f32).powi(2) + (y - (j / 23) as f32).powi(2)).sqrt())
                .fold(f32::INFINITY, f32::min);
            assert!((d[i] - brute).abs() < 1e-4, "pixel {i}: {} vs {brute}", d[i]);
        }
    }

    #[test]
    fn cleanup_keeps_one_person_and_fills_its_holes() {
        // A 10x10 square with a hole, plus a speck elsewhere.
        let (w, h) = (20u32, 20u32);
        let mut l = vec![-1.0f32; 400];
        for y in 2..12 {
            for x in 2..12 {
                l[y * 20 + x] = 1.0;
            }
        }
        l[6 * 20 + 6] = -1.0;
        l[17 * 20 + 17] = 1.0;
        let m = PersonMask::fuse(w, h, Some(&l), None);
        assert_eq!(m.area(), 100);
        assert!(m.inside[6 * 20 + 6] && !m.inside[17 * 20 + 17]);
    }

    #[test]
    fn a_confident_segmentation_overrides_a_colour_match_but_not_a_clear_difference() {
        let (w, h) = (3u32, 1u32);
        let diff = [-3.0, 8.0, -3.0]; // matches plate, clearly differs, matches plate
        let seg = [0.99, 0.01, 0.3];
        let m = PersonMask { width: w, height: h, inside: (0..3).map(|i| diff[i] + log_odds(seg[i]) > 0.0).collect() };
        assert_eq!(m.inside, [true, true, false]);
    }
}
