//! Bilinear resizing as PyTorch's `F.interpolate(mode="bilinear", align_corners=False)` (what TeCH's guidance
//! uses to bring a render to the diffusion model's 512 x 512) and its adjoint, for the gradient on the way back.

/// Source taps of torch's bilinear interpolation with `align_corners=False`: for each destination index, the two
/// source indices and the weight of the second.
fn taps(src: usize, dst: usize) -> Vec<(usize, usize, f32)> {
    let scale = src as f32 / dst as f32;
    (0..dst)
        .map(|i| {
            let s = ((i as f32 + 0.5) * scale - 0.5).max(0.0);
            let i0 = (s.floor() as usize).min(src - 1);
            let i1 = (i0 + 1).min(src - 1);
            (i0, i1, s - i0 as f32)
        })
        .collect()
}

/// Bilinear resize of an interleaved image (`channels` values per pixel), as `F.interpolate(..., "bilinear",
/// align_corners=False)` without antialiasing.
pub fn resize_bilinear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize, channels: usize) -> Vec<f32> {
    if (sw, sh) == (dw, dh) {
        return src.to_vec();
    }
    let (tx, ty) = (taps(sw, dw), taps(sh, dh));
    let mut out = vec![0.0; dw * dh * channels];
    for (y, &(y0, y1, fy)) in ty.iter().enumerate() {
        for (x, &(x0, x1, fx)) in tx.iter().enumerate() {
            for c in 0..channels {
                let at = |xx: usize, yy: usize| src[(yy * sw + xx) * channels + c];
                let top = at(x0, y0) * (1.0 - fx) + at(x1, y0) * fx;
                let bottom = at(x0, y1) * (1.0 - fx) + at(x1, y1) * fx;
                out[(y * dw + x) * channels + c] = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
    out
}

/// The adjoint of [`resize_bilinear`] (the gradient with respect to the source for one with respect to the
/// destination).
pub fn resize_bilinear_adjoint(
    grad_dst: &[f32],
    sw: usize,
    sh: usize,
    dw: usize,
    dh: usize,
    channels: usize,
) -> Vec<f32> {
    if (sw, sh) == (dw, dh) {
        return grad_dst.to_vec();
    }
    let (tx, ty) = (taps(sw, dw), taps(sh, dh));
    let mut out = vec![0.0; sw * sh * channels];
    for (y, &(y0, y1, fy)) in ty.iter().enumerate() {
        for (x, &(x0, x1, fx)) in tx.iter().enumerate() {
            for c in 0..channels {
                let g = grad_dst[(y * dw + x) * channels + c];
                let mut add = |xx: usize, yy: usize, w: f32| out[(yy * sw + xx) * channels + c] += g * w;
                add(x0, y0, (1.0 - fx) * (1.0 - fy));
                add(x1, y0, fx * (1.0 - fy));
                add(x0, y1, (1.0 - fx) * fy);
                add(x1, y1, fx * fy);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    #[test]
    fn the_adjoint_of_the_resize_is_its_transpose() {
        // <R x, y> = <x, Rᵀ y> for random x, y, down and up.
        let mut rng = SplitMix64::new(3);
        for (sw, sh, dw, dh) in [(7, 5, 16, 12), (16, 12, 7, 5), (9, 9, 9, 9)] {
            let x: Vec<f32> = (0..sw * sh * 3).map(|_| rng.next_f32()).collect();
            let y: Vec<f32> = (0..dw * dh * 3).map(|_| rng.next_f32()).collect();
            let rx = resize_bilinear(&x, sw, sh, dw, dh, 3);
            let ry = resize_bilinear_adjoint(&y, sw, sh, dw, dh, 3);
            let a: f64 = rx.iter().zip(&y).map(|(p, q)| (p * q) as f64).sum();
            let b: f64 = x.iter().zip(&ry).map(|(p, q)| (p * q) as f64).sum();
            assert!((a - b).abs() < 1e-3 * a.abs(), "{sw}x{sh} -> {dw}x{dh}: {a} vs {b}");
        }
        // A constant stays constant.
        let c = resize_bilinear(&[0.25; 5 * 4 * 3], 5, 4, 11, 9, 3);
        assert!(c.iter().all(|v| (v - 0.25).abs() < 1e-6));
    }
}
