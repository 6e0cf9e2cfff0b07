//! The texture stage's losses (TeCH 3.4), each with its gradient with respect to the rendered colours.

use glam::Vec3;

/// L_recon, the MSE part: mean over the occlusion mask's pixels of ||I - I'||² (the paper's λ_MSE-weighted
/// term; its LPIPS term needs a network and is left out). `rendered` and `photo` hold the masked pixels only.
/// Returns the loss and ∂L/∂rendered.
pub fn l_recon(rendered: &[Vec3], photo: &[Vec3]) -> (f32, Vec<Vec3>) {
    let n = rendered.len().max(1) as f32;
    let mut loss = 0.0f64;
    let grad = rendered
        .iter()
        .zip(photo)
        .map(|(&r, &p)| {
            let d = r - p;
            loss += d.length_squared() as f64;
            2.0 * d / n
        })
        .collect();
    ((loss / n as f64) as f32, grad)
}

/// L_CD: the chamfer distance between two colour point sets (a novel view's foreground pixels `rendered` and
/// the input view's `photo`), both directions, each as a mean over its set (the paper sums; means make the weight
/// independent of the view size). Returns the loss and ∂L/∂rendered (the photo's colours are fixed).
pub fn l_cd(rendered: &[Vec3], photo: &[Vec3]) -> (f32, Vec<Vec3>) {
    if rendered.is_empty() || photo.is_empty() {
        return (0.0, vec![Vec3::ZERO; rendered.len()]);
    }
    let nearest = |x: Vec3, set: &[Vec3]| -> (usize, f32) {
        let mut best = (0, f32::INFINITY);
        for (i, &y) in set.iter().enumerate() {
            let d = (x - y).length_squared();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    };
    let (nx, ny) = (rendered.len() as f32, photo.len() as f32);
    let mut grad = vec![Vec3::ZERO; rendered.len()];
    let mut loss = 0.0f64;
    for (i, &x) in rendered.iter().enumerate() {
        let (j, d) = nearest(x, photo);
        loss += d as f64 / nx as f64;
        grad[i] += 2.0 * (x - photo[j]) / nx;
    }
    for &y in photo {
        let (i, d) = nearest(y, rendered);
        loss += d as f64 / ny as f64;
        grad[i] += 2.0 * (rendered[i] - y) / ny;
    }
    (loss as f32, grad)
}
