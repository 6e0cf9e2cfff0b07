//! The geometry stage's losses (TeCH section 3.3), each returning its value and its gradient with respect to
//! what the renderer or the mesh produced. Generic over [`Float`] so that the f64 finite-difference tests check
//! exactly the code that runs in f32.

use crate::render::diff::{Float, V3};

/// L_sil (TeCH eq. 6) on the antialiased coverage `m` of the input view against the person mask `s` (soft, in
/// [0, 1]), per pixel: ‖S − M‖² (mean over pixels) plus the edge term. The paper's edge term sums, over the
/// rendered silhouette's edge pixels, the distance to the nearest mask edge pixel; here it is written as a
/// field over all pixels that only silhouette pixels can change: M·d_out + (1 − M)·d_in, with d_out the distance
/// to the mask (0 inside it) and d_in the distance to the background (0 outside), both in image heights. A
/// rendered edge outside the mask is pulled in, one inside it pushed out, each with the strength of its
/// distance, which is the edge term's gradient; its value is zero exactly when the silhouettes agree.
pub fn l_sil<T: Float>(m: &[T], s: &[T], d_out: &[T], d_in: &[T], lambda_edge: T) -> (T, Vec<T>) {
    let n = T::from_f64(m.len().max(1) as f64);
    let mut value = T::ZERO;
    let grad = (0..m.len())
        .map(|i| {
            let r = m[i] - s[i];
            value += r * r + lambda_edge * (m[i] * d_out[i] + (T::ONE - m[i]) * d_in[i]);
            (T::from_f64(2.0) * r + lambda_edge * (d_out[i] - d_in[i])) / n
        })
        .collect();
    (value / n, grad)
}

/// L_depth: the rendered depth against the aligned sensor depth (OAK-D), robust to its holes and outliers.
/// Pixels count where the mesh covers them, the sensor measured (`sensor` > 0) and the person mask holds;
/// a residual beyond `gate` (the sensor saw something else: the backdrop through a gap, a flying pixel) is
/// dropped, and the rest go through a Huber loss with threshold `delta` (metres), mean over counted pixels.
pub fn l_depth<T: Float>(
    rendered: &[T],
    covered: &[bool],
    sensor: &[T],
    mask: &[bool],
    delta: T,
    gate: T,
) -> (T, Vec<T>) {
    let mut value = T::ZERO;
    let mut count = 0usize;
    let mut grad = vec![T::ZERO; rendered.len()];
    for i in 0..rendered.len() {
        if !(covered[i] && mask[i] && sensor[i] > T::ZERO) {
            continue;
        }
        let r = rendered[i] - sensor[i];
        if r.abs() > gate {
            continue;
        }
        count += 1;
        if r.abs() <= delta {
            value += T::from_f64(0.5) * r * r;
            grad[i] = r;
        } else {
            value += delta * (r.abs() - T::from_f64(0.5) * delta);
            grad[i] = if r > T::ZERO { delta } else { -delta };
        }
    }
    if count == 0 {
        return (T::ZERO, grad);
    }
    let n = T::from_f64(count as f64);
    grad.iter_mut().for_each(|g| *g = *g / n);
    (value / n, grad)
}

/// The MSE part of L_norm (TeCH eq. 8): rendered camera-space normals against an estimated normal map, over the
/// pixels where both exist (`valid`); 3 values per pixel. The LPIPS part needs a network (none shipped).
pub fn l_norm<T: Float>(rendered: &[T], estimated: &[T], valid: &[bool]) -> (T, Vec<T>) {
    let count = valid.iter().filter(|&&v| v).count();
    let mut grad = vec![T::ZERO; rendered.len()];
    if count == 0 {
        return (T::ZERO, grad);
    }
    let n = T::from_f64(count as f64);
    let mut value = T::ZERO;
    for (i, _) in valid.iter().enumerate().filter(|(_, v)| **v) {
        for c in 0..3 {
            let r = rendered[3 * i + c] - estimated[3 * i + c];
            value += r * r;
            grad[3 * i + c] = T::from_f64(2.0) * r / n;
        }
    }
    (value / n, grad)
}

/// L_lap, uniform Laplacian smoothing: mean over vertices of ‖v − mean of its neighbours‖² on the extracted
/// mesh, `edges` its unique edges. (The authors use PyTorch3D's uniform Laplacian; its norm is squared here so
/// that the gradient vanishes smoothly on flat regions.)
pub fn l_lap<T: Float>(positions: &[V3<T>], edges: &[[u32; 2]]) -> (T, Vec<V3<T>>) {
    let nv = positions.len();
    let mut degree = vec![0u32; nv];
    let mut sum = vec![[T::ZERO; 3]; nv];
    for &[a, b] in edges {
        let (a, b) = (a as usize, b as usize);
        degree[a] += 1;
        degree[b] += 1;
        for c in 0..3 {
            sum[a][c] += positions[b][c];
            sum[b][c] += positions[a][c];
        }
    }
    let n = T::from_f64(nv.max(1) as f64);
    let mut value = T::ZERO;
    // δ_v = v − Σ_u u / deg(v)
    let delta: Vec<V3<T>> = (0..nv)
        .map(|v| {
            if degree[v] == 0 {
                return [T::ZERO; 3];
            }
            let inv = T::ONE / T::from_u32(degree[v]);
            let d = [0, 1, 2].map(|c| positions[v][c] - sum[v][c] * inv);
            value += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            d
        })
        .collect();
    // ∂L/∂p_w = (2/n) (δ_w − Σ_{v ~ w} δ_v / deg(v))
    let two_n = T::from_f64(2.0) / n;
    let mut grad: Vec<V3<T>> = delta.iter().map(|d| d.map(|x| x * two_n)).collect();
    for &[a, b] in edges {
        let (a, b) = (a as usize, b as usize);
        for c in 0..3 {
            grad[b][c] -= two_n * delta[a][c] / T::from_u32(degree[a]);
            grad[a][c] -= two_n * delta[b][c] / T::from_u32(degree[b]);
        }
    }
    (value / n, grad)
}

/// λ_norm(t), TeCH's two-round cosine annealing (appendix, optimisation details): from λ_norm^base down to 0
/// over the coarse steps, then again over the fine steps.
pub fn lambda_norm(base: f32, t: usize, t_coarse: usize, t_fine: usize) -> f32 {
    let (k, span) = if t < t_coarse { (t, t_coarse) } else { (t - t_coarse, t_fine) };
    0.5 * base * (1.0 + (std::f32::consts::PI * k as f32 / span.max(1) as f32).cos())
}
