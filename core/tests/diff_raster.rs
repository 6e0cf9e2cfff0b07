//! The differentiable rasterizer (`render::diff`): f64 central finite differences against the analytic gradients
//! of every op, the parallel rasterizer against the serial one, degenerate input, and an icosphere fitted to the
//! MakeHuman body's mask and normal images from 8 views.

use glam::Vec3;
use lifelike_core::camera::Camera;
use lifelike_core::render::diff::{self, Float, Frame, Topology, V3};
use lifelike_core::render::raster::{self, NO_TRIANGLE, Rasterized};
use lifelike_core::rng::SplitMix64;

// ---------------------------------------------------------------------------------------------------------------
// Meshes and cameras

use lifelike_core::mesh::icosphere;

fn random_unit(rng: &mut SplitMix64) -> Vec3 {
    loop {
        let v = Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        if v.length_squared() > 0.05 && v.length_squared() <= 1.0 {
            return v.normalize();
        }
    }
}

/// A bumpy closed blob (icosphere, radial noise) or a soup of overlapping open triangles, seen by a random camera.
fn random_scene(seed: u64, size: u32) -> (Camera, Vec<Vec3>, Vec<[u32; 3]>) {
    let mut rng = SplitMix64::new(seed);
    let (positions, triangles) = if seed.is_multiple_of(2) {
        let (v, f) = icosphere(1);
        let v = v.iter().map(|p| *p * rng.range(0.8, 1.15) * 0.8).collect();
        (v, f)
    } else {
        let mut v = Vec::new();
        let mut f = Vec::new();
        for t in 0..4u32 {
            let centre = Vec3::new(rng.range(-0.4, 0.4), rng.range(-0.4, 0.4), rng.range(-0.4, 0.4));
            for _ in 0..3 {
                v.push(centre + 0.9 * random_unit(&mut rng));
            }
            f.push([3 * t, 3 * t + 1, 3 * t + 2]);
        }
        (v, f)
    };
    let eye = random_unit(&mut rng) * rng.range(2.5, 3.5);
    let up = if eye.normalize().y.abs() > 0.9 { Vec3::X } else { Vec3::Y };
    (Camera::look_at(eye, Vec3::ZERO, up, size, size, 45.0), positions, triangles)
}

// ---------------------------------------------------------------------------------------------------------------
// The ops as scalar losses L = Σ w · image, generic so that f64 runs the finite differences

#[derive(Clone, Copy, Debug, PartialEq)]
enum Op {
    /// Constant vertex colours interpolated (position gradient through the barycentrics only).
    Interpolate,
    /// The same colours interpolated and antialiased.
    Antialias,
    /// Coverage antialiased: the silhouette mask.
    Mask,
    /// Camera-space depth.
    Depth,
    /// Area-weighted vertex normals, world space, interpolated and antialiased.
    VertexNormals,
    /// Face normals, world space, flat and antialiased.
    FaceNormals,
    /// Vertex normals rotated into camera space, interpolated.
    CameraNormals,
}

struct Inputs {
    camera: Camera,
    triangles: Vec<[u32; 3]>,
    raster: Rasterized,
    topology: Topology,
    colours: Vec<f64>,
    weights: Vec<f64>,
}

fn inputs(camera: Camera, positions: &[Vec3], triangles: Vec<[u32; 3]>, seed: u64) -> Inputs {
    let raster = diff::rasterize(&camera, positions, &triangles).unwrap();
    let mut rng = SplitMix64::new(seed ^ 0x5EED);
    let colours = (0..positions.len() * 3).map(|_| rng.range(0.0, 1.0) as f64).collect();
    let weights = (0..raster.triangle.len() * 3).map(|_| rng.range(-1.0, 1.0) as f64).collect();
    let topology = Topology::new(&triangles);
    Inputs { camera, triangles, raster, topology, colours, weights }
}

fn cast<T: Float>(v: &[f64]) -> Vec<T> {
    v.iter().map(|&x| T::from_f64(x)).collect()
}

fn add_into<T: Float>(a: &mut [V3<T>], b: &[V3<T>]) {
    for (a, b) in a.iter_mut().zip(b) {
        for k in 0..3 {
            a[k] += b[k];
        }
    }
}

/// The loss and its analytic gradient w.r.t. the positions.
fn loss<T: Float>(op: Op, inp: &Inputs, positions: &[V3<T>]) -> (T, Vec<V3<T>>) {
    let frame = Frame::new(&inp.camera, positions, &inp.triangles, &inp.raster).unwrap();
    let px = frame.pixels();
    let channels = if matches!(op, Op::Mask | Op::Depth) { 1 } else { 3 };
    let w: Vec<T> = cast(&inp.weights[..px * channels]);
    let dot = |img: &[T]| img.iter().zip(&w).fold(T::ZERO, |s, (a, b)| s + *a * *b);
    let colours: Vec<T> = cast(&inp.colours);
    let mut grad = vec![[T::ZERO; 3]; positions.len()];
    let value = match op {
        Op::Interpolate => {
            let img = frame.interpolate(&colours, 3).unwrap();
            let (_, gb) = frame.interpolate_backward(&colours, 3, &w).unwrap();
            grad = frame.barycentric_backward(&gb).unwrap();
            dot(&img)
        }
        Op::Antialias | Op::VertexNormals | Op::FaceNormals => {
            let (attr, flat) = match op {
                Op::Antialias => (colours.clone(), false),
                Op::VertexNormals => (diff::vertex_normals(positions, &inp.triangles).concat(), false),
                _ => (diff::face_normals(positions, &inp.triangles), true),
            };
            let img = if flat { frame.face_values(&attr, 3).unwrap() } else { frame.interpolate(&attr, 3).unwrap() };
            let (aa, pairs) = frame.antialias(&inp.topology, &img, 3).unwrap();
            let (g_img, g_pos) = frame.antialias_backward(&pairs, &img, 3, &w).unwrap();
            add_into(&mut grad, &g_pos);
            let g_attr = if flat {
                frame.face_values_backward(3, &g_img).unwrap()
            } else {
                let (g_attr, gb) = frame.interpolate_backward(&attr, 3, &g_img).unwrap();
                add_into(&mut grad, &frame.barycentric_backward(&gb).unwrap());
                g_attr
            };
            match op {
                Op::VertexNormals => {
                    let g: Vec<V3<T>> = g_attr.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
                    add_into(&mut grad, &diff::vertex_normals_backward(positions, &inp.triangles, &g));
                }
                Op::FaceNormals => {
                    add_into(&mut grad, &diff::face_normals_backward(positions, &inp.triangles, &g_attr))
                }
                _ => {}
            }
            dot(&aa)
        }
        Op::Mask => {
            let cov = frame.coverage();
            let (aa, pairs) = frame.antialias(&inp.topology, &cov, 1).unwrap();
            let (_, g_pos) = frame.antialias_backward(&pairs, &cov, 1, &w).unwrap();
            grad = g_pos;
            dot(&aa)
        }
        Op::Depth => {
            grad = frame.depth_backward(&w).unwrap();
            dot(&frame.depth())
        }
        Op::CameraNormals => {
            let vn = diff::vertex_normals(positions, &inp.triangles).concat();
            let cam = diff::rotate_to_camera(&frame.camera, &vn);
            let img = frame.interpolate(&cam, 3).unwrap();
            let (g_cam, gb) = frame.interpolate_backward(&cam, 3, &w).unwrap();
            grad = frame.barycentric_backward(&gb).unwrap();
            let g_vn = diff::rotate_to_camera_backward(&frame.camera, &g_cam);
            let g: Vec<V3<T>> = g_vn.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
            add_into(&mut grad, &diff::vertex_normals_backward(positions, &inp.triangles, &g));
            dot(&img)
        }
    };
    (value, grad)
}

/// Largest |a − b| over all components, relative to the largest |b|.
fn rel_err(a: &[V3<f64>], b: &[V3<f64>]) -> (f64, f64) {
    let scale = b.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = a.iter().flatten().zip(b.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    (err / scale.max(1e-300), scale)
}

/// f64 analytic vs f64 central differences (bound `F64_BOUND`), and the f32 analytic path vs the f64 one
/// (bound `F32_BOUND`), both as the largest component error relative to the largest gradient component.
/// The rasterization (triangle ids) is held fixed, as visibility is piecewise constant: the function is smooth
/// unless a step of h = 1e-6 m moves a silhouette crossing past a pixel centre or through a midpoint, which these
/// seeded scenes avoid (a crossed discontinuity would show as an error many orders above the bound).
const F64_BOUND: f64 = 1e-7;
const F32_BOUND: f64 = 2e-4;

#[test]
fn every_op_matches_central_finite_differences_in_f64() {
    let ops =
        [Op::Interpolate, Op::Antialias, Op::Mask, Op::Depth, Op::VertexNormals, Op::FaceNormals, Op::CameraNormals];
    for op in ops {
        let (mut worst64, mut worst32) = (0.0f64, 0.0f64);
        let mut nonzero = 0;
        for seed in 0..6u64 {
            let (camera, positions, triangles) = random_scene(seed, 32);
            let inp = inputs(camera, &positions, triangles, seed);
            let p64: Vec<V3<f64>> = diff::to_arrays(&positions);
            let p32: Vec<V3<f32>> = diff::to_arrays(&positions);
            let (_, analytic) = loss::<f64>(op, &inp, &p64);
            let (_, g32) = loss::<f32>(op, &inp, &p32);
            let g32: Vec<V3<f64>> = g32.iter().map(|g| g.map(|v| v as f64)).collect();
            let h = 1e-6;
            let mut numeric = vec![[0.0f64; 3]; p64.len()];
            for v in 0..p64.len() {
                for k in 0..3 {
                    let mut p = p64.clone();
                    p[v][k] += h;
                    let up = loss::<f64>(op, &inp, &p).0;
                    p[v][k] -= 2.0 * h;
                    let down = loss::<f64>(op, &inp, &p).0;
                    numeric[v][k] = (up - down) / (2.0 * h);
                }
            }
            let (e64, scale) = rel_err(&analytic, &numeric);
            if scale == 0.0 {
                continue;
            }
            nonzero += 1;
            let (e32, _) = rel_err(&g32, &analytic);
            assert!(
                e64 <= F64_BOUND,
                "{op:?} seed {seed}: f64 analytic vs finite differences {e64:.2e} > {F64_BOUND:.0e} (scale {scale:.3e})"
            );
            assert!(e32 <= F32_BOUND, "{op:?} seed {seed}: f32 vs f64 analytic {e32:.2e} > {F32_BOUND:.0e}");
            worst64 = worst64.max(e64);
            worst32 = worst32.max(e32);
        }
        assert!(nonzero >= 4, "{op:?}: only {nonzero} scenes with a non-zero gradient");
        eprintln!("{op:?}: {nonzero} scenes, f64 vs central differences {worst64:.1e}, f32 vs f64 {worst32:.1e}");
    }
}

#[test]
fn attribute_gradients_match_central_differences_and_antialias_colour_gradients_too() {
    for seed in 0..4u64 {
        let (camera, positions, triangles) = random_scene(seed, 32);
        let inp = inputs(camera, &positions, triangles, seed);
        let p: Vec<V3<f64>> = diff::to_arrays(&positions);
        let frame = Frame::new(&inp.camera, &p, &inp.triangles, &inp.raster).unwrap();
        let w = &inp.weights[..frame.pixels() * 3];
        let f = |attr: &[f64]| -> f64 {
            let img = frame.interpolate(attr, 3).unwrap();
            let (aa, _) = frame.antialias(&inp.topology, &img, 3).unwrap();
            aa.iter().zip(w).map(|(a, b)| a * b).sum()
        };
        let img = frame.interpolate(&inp.colours, 3).unwrap();
        let (_, pairs) = frame.antialias(&inp.topology, &img, 3).unwrap();
        let (g_img, _) = frame.antialias_backward(&pairs, &img, 3, w).unwrap();
        let (g_attr, _) = frame.interpolate_backward(&inp.colours, 3, &g_img).unwrap();
        let h = 1e-6;
        let mut worst = 0.0f64;
        let scale = g_attr.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..inp.colours.len() {
            let mut a = inp.colours.clone();
            a[i] += h;
            let up = f(&a);
            a[i] -= 2.0 * h;
            let numeric = (up - f(&a)) / (2.0 * h);
            worst = worst.max((numeric - g_attr[i]).abs() / scale);
        }
        assert!(scale > 0.0 && worst <= 1e-7, "seed {seed}: attribute gradient error {worst:.2e}");
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The rasterizer itself, and degenerate input

#[test]
fn the_parallel_rasterizer_is_the_serial_one_bit_for_bit_on_the_body() {
    let (positions, triangles) = body();
    for (k, size) in [(0u32, 96u32), (3, 200)] {
        let angle = k as f32 * 0.8;
        let camera = Camera::look_at(
            Vec3::new(2.5 * angle.sin(), 1.0, 2.5 * angle.cos()),
            Vec3::new(0.0, 0.9, 0.0),
            Vec3::Y,
            size,
            size + 7,
            45.0,
        );
        let serial = raster::rasterize(&camera, &positions, &triangles);
        let parallel = diff::rasterize(&camera, &positions, &triangles).unwrap();
        assert_eq!(serial.triangle, parallel.triangle);
        assert_eq!(
            serial.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>(),
            parallel.depth.iter().map(|d| d.to_bits()).collect::<Vec<_>>()
        );
        assert!(serial.barycentric == parallel.barycentric);
        let covered = serial.triangle.iter().filter(|&&t| t != NO_TRIANGLE).count();
        assert!(covered * 20 > (size * size) as usize, "{covered} pixels covered");
    }
}

#[test]
fn the_ray_barycentrics_agree_with_the_rasterizers() {
    let (positions, triangles) = body();
    let camera = Camera::look_at(Vec3::new(0.4, 1.2, 2.4), Vec3::new(0.0, 0.9, 0.0), Vec3::Y, 128, 160, 50.0);
    let r = diff::rasterize(&camera, &positions, &triangles).unwrap();
    let p: Vec<V3<f64>> = diff::to_arrays(&positions);
    let frame = Frame::new(&camera, &p, &triangles, &r).unwrap();
    let depth = frame.depth();
    let mut worst = (0.0f64, 0.0f64);
    for i in 0..r.triangle.len() {
        if r.triangle[i] != NO_TRIANGLE {
            for k in 0..3 {
                worst.0 = worst.0.max((frame.barycentric[i][k] - r.barycentric[i][k] as f64).abs());
            }
            worst.1 = worst.1.max((depth[i] - r.depth[i] as f64).abs() / depth[i]);
        }
    }
    assert!(worst.0 < 1e-3 && worst.1 < 1e-5, "barycentric {:.1e}, relative depth {:.1e}", worst.0, worst.1);
}

#[test]
fn degenerate_meshes_give_defined_results_and_finite_gradients() {
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 24, 24, 50.0);
    // Empty mesh.
    let r = diff::rasterize(&camera, &[], &[]).unwrap();
    assert!(r.triangle.iter().all(|&t| t == NO_TRIANGLE));
    let empty: Vec<V3<f32>> = Vec::new();
    let frame = Frame::new(&camera, &empty, &[], &r).unwrap();
    let (mask, pairs) = frame.antialias(&Topology::new(&[]), &frame.coverage(), 1).unwrap();
    assert!(mask.iter().all(|&m| m == 0.0) && pairs.is_empty());
    // Out-of-range index: an error, not a panic.
    assert!(diff::rasterize(&camera, &[Vec3::ZERO], &[[0, 1, 2]]).is_err());
    // A fan mixing a good triangle with zero-area, behind-camera, near-plane-crossing and NaN/inf triangles.
    let (positions, triangles) = degenerate_fan();
    let r = diff::rasterize(&camera, &positions, &triangles).unwrap();
    assert!(r.triangle.iter().all(|&t| t == 0 || t == NO_TRIANGLE), "only the good triangle is drawn");
    assert!(r.triangle.contains(&0));
    let p: Vec<V3<f32>> = diff::to_arrays(&positions);
    let topo = Topology::new(&triangles);
    let frame = Frame::new(&camera, &p, &triangles, &r).unwrap();
    let cov = frame.coverage();
    let (mask, pairs) = frame.antialias(&topo, &cov, 1).unwrap();
    assert!(mask.iter().all(|m| m.is_finite()) && !pairs.is_empty());
    let g = vec![1.0f32; frame.pixels()];
    let (_, gp) = frame.antialias_backward(&pairs, &cov, 1, &g).unwrap();
    let vn = diff::vertex_normals(&p, &triangles).concat();
    let img = frame.interpolate(&vn, 3).unwrap();
    let (g_vn, gb) = frame.interpolate_backward(&vn, 3, &vec![1.0; frame.pixels() * 3]).unwrap();
    let g_vn: Vec<V3<f32>> = g_vn.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let gp2 = frame.barycentric_backward(&gb).unwrap();
    let gp3 = diff::vertex_normals_backward(&p, &triangles, &g_vn);
    let gp4 = diff::face_normals_backward(&p, &triangles, &vec![1.0; triangles.len() * 3]);
    let gd = frame.depth_backward(&g).unwrap();
    assert!(img.iter().all(|v| v.is_finite()));
    for (name, grad) in
        [("antialias", &gp), ("barycentric", &gp2), ("vertex normals", &gp3), ("face normals", &gp4), ("depth", &gd)]
    {
        assert!(grad.iter().flatten().all(|v| v.is_finite()), "{name}: non-finite gradient");
    }
    assert!(gp.iter().flatten().any(|&v| v != 0.0), "the good triangle's silhouette still has a gradient");
    // Size mismatches are errors.
    assert!(frame.interpolate(&vn[..3], 3).is_err());
    assert!(frame.antialias(&Topology::new(&triangles[..1]), &cov, 1).is_err());
    let other = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 20, 24, 50.0);
    assert!(Frame::new(&other, &p, &triangles, &r).is_err());
}

#[test]
fn the_antialiased_mask_approximates_pixel_coverage_better_than_the_aliased_one() {
    // Squares parallel to the image plane, rotated by various angles; reference: 32x32 samples per pixel box.
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 64, 64, 40.0);
    for k in 0..6 {
        let angle = 0.13 + k as f32 * 0.27;
        let (c, s) = (angle.cos(), angle.sin());
        let half = 0.37 + 0.01 * k as f32;
        let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .map(|(x, y): (f32, f32)| Vec3::new(half * (c * x - s * y) + 0.013, half * (s * x + c * y) - 0.021, 0.0));
        let triangles = vec![[0, 1, 2], [0, 2, 3]];
        let r = diff::rasterize(&camera, &corners, &triangles).unwrap();
        let p: Vec<V3<f64>> = diff::to_arrays(&corners);
        let frame = Frame::new(&camera, &p, &triangles, &r).unwrap();
        let cov = frame.coverage();
        let (mask, _) = frame.antialias(&Topology::new(&triangles), &cov, 1).unwrap();
        let screen: Vec<[f64; 2]> = frame.screen.clone();
        let inside = |x: f64, y: f64| {
            let side = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
            let s: Vec<f64> = (0..4).map(|i| side(screen[i], screen[(i + 1) % 4])).collect();
            s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0)
        };
        let (mut aliased, mut antialiased, mut edge_pixels) = (0.0, 0.0, 0);
        for i in 0..cov.len() {
            let (px, py) = ((i % 64) as f64, (i / 64) as f64);
            let n = 32;
            let hits = (0..n * n)
                .filter(|j| inside(px + ((j % n) as f64 + 0.5) / n as f64, py + ((j / n) as f64 + 0.5) / n as f64))
                .count();
            let exact = hits as f64 / (n * n) as f64;
            if exact > 0.0 && exact < 1.0 {
                edge_pixels += 1;
                aliased += (cov[i] - exact).abs();
                antialiased += (mask[i] - exact).abs();
            }
        }
        let (aliased, antialiased) = (aliased / edge_pixels as f64, antialiased / edge_pixels as f64);
        eprintln!(
            "angle {angle:.2}: mean coverage error on {edge_pixels} edge pixels: {aliased:.3} aliased, {antialiased:.3} antialiased"
        );
        assert!(antialiased < 0.06 && antialiased < 0.25 * aliased, "angle {angle}: {antialiased} vs {aliased}");
    }
}

#[test]
fn antialias_finds_the_silhouette_of_a_mesh_denser_than_the_pixels() {
    // The body (27k triangles) at 128x128: many triangles are smaller than a pixel, so the silhouette edge often
    // belongs to a sliver beside the triangle under the foreground pixel's centre.
    let (positions, triangles) = body();
    let camera = Camera::look_at(Vec3::new(0.8, 1.2, 2.6), Vec3::new(0.0, 0.9, 0.0), Vec3::Y, 128, 128, 45.0);
    let r = diff::rasterize(&camera, &positions, &triangles).unwrap();
    let p: Vec<V3<f32>> = diff::to_arrays(&positions);
    let frame = Frame::new(&camera, &p, &triangles, &r).unwrap();
    let (_, pairs) = frame.antialias(&Topology::new(&triangles), &frame.coverage(), 1).unwrap();
    // Pixel pairs across the outer silhouette (one covered, one empty), each counted once.
    let mut outline = std::collections::HashSet::new();
    for y in 0..128usize {
        for x in 0..128usize {
            let i = y * 128 + x;
            for j in [(x + 1 < 128).then_some(i + 1), (y + 1 < 128).then_some(i + 128)].into_iter().flatten() {
                if (r.triangle[i] == NO_TRIANGLE) != (r.triangle[j] == NO_TRIANGLE) {
                    outline.insert((i, j));
                }
            }
        }
    }
    let found =
        pairs.iter().filter(|p| outline.contains(&((p.dst.min(p.src)) as usize, (p.dst.max(p.src)) as usize))).count();
    let share = found as f64 / outline.len() as f64;
    eprintln!(
        "outline pixel pairs {}, blended {found} ({:.0}%), all blended pairs {}",
        outline.len(),
        100.0 * share,
        pairs.len()
    );
    // Pairs along the axis an edge is more parallel to are left to the other axis, so not every outline pair
    // is blended; for a curved outline that leaves 50-100% per edge direction.
    assert!(share > 0.6, "only {:.0}% of the outline pairs blended", 100.0 * share);
}

/// A good triangle among zero-area, behind-camera, near-plane-crossing and NaN/inf ones (camera at z = 3).
fn degenerate_fan() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let positions = vec![
        Vec3::new(-0.5, -0.5, 0.0),
        Vec3::new(0.5, -0.5, 0.0),
        Vec3::new(0.0, 0.5, 0.0),
        Vec3::new(0.25, 0.0, 0.0), // [0, 3, 3] and [0, 1, 1] below have zero area
        Vec3::new(0.0, 0.0, 5.0),  // behind the camera
        Vec3::new(f32::NAN, 0.0, 0.0),
        Vec3::new(f32::INFINITY, 0.0, 0.0),
        Vec3::new(0.2, 0.2, 3.0), // on the camera plane
    ];
    let triangles = vec![[0, 1, 2], [0, 1, 1], [0, 3, 3], [0, 1, 4], [1, 2, 5], [2, 0, 6], [0, 2, 7], [4, 5, 6]];
    (positions, triangles)
}

// ---------------------------------------------------------------------------------------------------------------
// Convergence: an icosphere fitted to the body's masks and normal images

fn body() -> (Vec<Vec3>, Vec<[u32; 3]>) {
    use lifelike_core::body::{BodyModel, ShapeParams};
    let model = BodyModel::load_default().unwrap();
    let mut v = model.shape(&ShapeParams::default());
    v.truncate(model.body_vertex_count);
    (v, model.triangles.clone())
}

/// Splits every triangle into four at its edge midpoints (no smoothing).
fn subdivide(v: &[Vec3], f: &[[u32; 3]]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut v = v.to_vec();
    let mut mid = std::collections::HashMap::new();
    let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vec3>| {
        *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
            v.push((v[a as usize] + v[b as usize]) * 0.5);
            v.len() as u32 - 1
        })
    };
    let mut next = Vec::with_capacity(f.len() * 4);
    for &[a, b, c] in f {
        let (ab, bc, ca) = (midpoint(a, b, &mut v), midpoint(b, c, &mut v), midpoint(c, a, &mut v));
        next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
    }
    (v, next)
}

fn neighbours(n: usize, f: &[[u32; 3]]) -> Vec<Vec<u32>> {
    let mut adj = vec![Vec::new(); n];
    for tri in f {
        for k in 0..3 {
            let (a, b) = (tri[k], tri[(k + 1) % 3]);
            if !adj[a as usize].contains(&b) {
                adj[a as usize].push(b);
                adj[b as usize].push(a);
            }
        }
    }
    adj
}

/// λ Σ_v |v − mean(neighbours)|² (uniform Laplacian) and its gradient, added into `grad`.
fn laplacian(v: &[Vec3], adj: &[Vec<u32>], lambda: f32, grad: &mut [Vec3]) -> f32 {
    let lap: Vec<Vec3> = (0..v.len())
        .map(|i| v[i] - adj[i].iter().map(|&j| v[j as usize]).sum::<Vec3>() / adj[i].len().max(1) as f32)
        .collect();
    for i in 0..v.len() {
        grad[i] += 2.0 * lambda * lap[i];
        let share = 2.0 * lambda * lap[i] / adj[i].len().max(1) as f32;
        for &j in &adj[i] {
            grad[j as usize] -= share;
        }
    }
    lambda * lap.iter().map(|l| l.length_squared()).sum::<f32>()
}

struct View {
    camera: Camera,
    mask: Vec<f32>,
    normals: Vec<f32>,
}

/// Antialiased mask and world-space vertex-normal image of a mesh, and (with targets) the L2 loss and its
/// position gradient added into `grad`.
fn render_loss(
    camera: &Camera,
    v: &[Vec3],
    f: &[[u32; 3]],
    topo: &Topology,
    target: Option<(&View, f32, &mut [Vec3])>,
) -> (Vec<f32>, Vec<f32>, f32) {
    let r = diff::rasterize(camera, v, f).unwrap();
    let p: Vec<V3<f32>> = diff::to_arrays(v);
    let frame = Frame::new(camera, &p, f, &r).unwrap();
    let cov = frame.coverage();
    let (mask, mask_pairs) = frame.antialias(topo, &cov, 1).unwrap();
    let vn = diff::vertex_normals(&p, f).concat();
    let img = frame.interpolate(&vn, 3).unwrap();
    let (normals, pairs) = frame.antialias(topo, &img, 3).unwrap();
    let Some((view, normal_weight, grad)) = target else { return (mask, normals, 0.0) };
    let n = frame.pixels() as f32;
    let g_mask: Vec<f32> = mask.iter().zip(&view.mask).map(|(a, b)| 2.0 * (a - b) / n).collect();
    let g_norm: Vec<f32> = normals.iter().zip(&view.normals).map(|(a, b)| normal_weight * 2.0 * (a - b) / n).collect();
    let loss = mask.iter().zip(&view.mask).map(|(a, b)| (a - b) * (a - b)).sum::<f32>() / n
        + normal_weight * normals.iter().zip(&view.normals).map(|(a, b)| (a - b) * (a - b)).sum::<f32>() / n;
    let (_, gp_mask) = frame.antialias_backward(&mask_pairs, &cov, 1, &g_mask).unwrap();
    let (g_img, gp_aa) = frame.antialias_backward(&pairs, &img, 3, &g_norm).unwrap();
    let (g_vn, gb) = frame.interpolate_backward(&vn, 3, &g_img).unwrap();
    let gp_bary = frame.barycentric_backward(&gb).unwrap();
    let g_vn: Vec<V3<f32>> = g_vn.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    let gp_vn = diff::vertex_normals_backward(&p, f, &g_vn);
    for i in 0..v.len() {
        for g in [gp_mask[i], gp_aa[i], gp_bary[i], gp_vn[i]] {
            grad[i] += Vec3::from(g);
        }
    }
    (mask, normals, loss)
}

fn chamfer(body: &(Vec<Vec3>, Vec<[u32; 3]>), v: &[Vec3], f: &[[u32; 3]]) -> f32 {
    use lifelike_core::eval::surface::{Surface, surface_distances};
    let gt = Surface::new("body", &body.0, &body.1).unwrap();
    let pred = Surface::new("icosphere", v, f).unwrap();
    surface_distances(&gt, &pred, 4000, 1).unwrap().chamfer
}

#[test]
fn an_icosphere_fitted_to_eight_views_of_the_body_cuts_chamfer_tenfold() {
    let body = body();
    let (lo, hi) =
        body.0.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(l, h), p| (l.min(*p), h.max(*p)));
    let centre = 0.5 * (lo + hi);
    let extent = (hi - lo).max_element();
    let (w, h) = (64, 128);
    let body_topo = Topology::new(&body.1);
    let views: Vec<View> = (0..8)
        .map(|k| {
            let azimuth = k as f32 * std::f32::consts::FRAC_PI_4;
            let elevation = if k % 2 == 0 { 0.25f32 } else { -0.15 };
            let dir = Vec3::new(azimuth.sin() * elevation.cos(), elevation.sin(), azimuth.cos() * elevation.cos());
            let camera = Camera::look_at(centre + 3.2 * dir, centre, Vec3::Y, w, h, 40.0);
            let (mask, normals, _) = render_loss(&camera, &body.0, &body.1, &body_topo, None);
            View { camera, mask, normals }
        })
        .collect();
    let (unit, mut f) = icosphere(3);
    // A sphere of radius 0.3 x the body's height at the centre of its bounds (it covers the torso, not the limbs).
    let radius = 0.3 * extent;
    let mut v: Vec<Vec3> = unit.iter().map(|p| centre + radius * *p).collect();
    let initial = chamfer(&body, &v, &f);
    eprintln!(
        "icosphere: {} vertices, {} triangles; images {w}x{h} x 8; initial Chamfer {:.2} cm",
        v.len(),
        f.len(),
        100.0 * initial
    );
    // Adam on the vertices (lr in metres), uniform Laplacian weight lambda, both decaying linearly to 20%; the
    // mesh is split 1:4 at step 250 so that the last steps can resolve hands and feet.
    let steps = 400;
    let refine_at = 250;
    let (lr0, lambda0, normal_weight) = (0.01, 0.5, 0.5);
    let mut topo = Topology::new(&f);
    let mut adj = neighbours(v.len(), &f);
    let (mut m, mut s) = (vec![Vec3::ZERO; v.len()], vec![Vec3::ZERO; v.len()]);
    let (b1, b2) = (0.9f32, 0.99f32);
    let mut t_adam = 0;
    let mut last = initial;
    for step in 0..=steps {
        if step == refine_at {
            (v, f) = subdivide(&v, &f);
            topo = Topology::new(&f);
            adj = neighbours(v.len(), &f);
            (m, s) = (vec![Vec3::ZERO; v.len()], vec![Vec3::ZERO; v.len()]);
            t_adam = 0;
        }
        let progress = step as f32 / steps as f32;
        let lambda = lambda0 * (1.0 - 0.8 * progress);
        let lr = lr0 * (1.0 - 0.8 * progress);
        let mut grad = vec![Vec3::ZERO; v.len()];
        let mut image_loss = 0.0;
        for view in &views {
            image_loss += render_loss(&view.camera, &v, &f, &topo, Some((view, normal_weight, &mut grad))).2;
        }
        let smooth = laplacian(&v, &adj, lambda, &mut grad);
        if step % 50 == 0 || step == steps {
            last = chamfer(&body, &v, &f);
            eprintln!(
                "step {step:4}: image loss {image_loss:.4}, laplacian {smooth:.5}, Chamfer {:.2} cm",
                100.0 * last
            );
        }
        if step == steps {
            break;
        }
        t_adam += 1;
        for i in 0..v.len() {
            m[i] = b1 * m[i] + (1.0 - b1) * grad[i];
            s[i] = b2 * s[i] + (1.0 - b2) * grad[i] * grad[i];
            let mh = m[i] / (1.0 - b1.powi(t_adam));
            let sh = s[i] / (1.0 - b2.powi(t_adam));
            v[i] -= lr * mh / (sh.map(f32::sqrt) + Vec3::splat(1e-8));
        }
    }
    eprintln!("Chamfer {:.2} cm -> {:.2} cm ({:.1}x)", 100.0 * initial, 100.0 * last, initial / last);
    assert!(last * 10.0 <= initial, "Chamfer {initial} -> {last}: less than 10x");
}

// ---------------------------------------------------------------------------------------------------------------
// The wgpu backend (lavapipe in CI) against the CPU reference

/// The wgpu tests' scenes: the body from 3 cameras (3-channel vertex normals), 4 random scenes (4 random
/// channels) and the degenerate fan (1 channel).
fn gpu_scenes() -> Vec<(Camera, Vec<Vec3>, Vec<[u32; 3]>, Vec<f32>)> {
    let (positions, triangles) = body();
    let normals: Vec<f32> = diff::vertex_normals(&diff::to_arrays::<f32>(&positions), &triangles).concat();
    let mut scenes: Vec<(Camera, Vec<Vec3>, Vec<[u32; 3]>, Vec<f32>)> = (0..3)
        .map(|k| {
            let a = k as f32 * 2.1;
            let camera = Camera::look_at(
                Vec3::new(2.6 * a.sin(), 1.1 + 0.3 * k as f32, 2.6 * a.cos()),
                Vec3::new(0.0, 0.9, 0.0),
                Vec3::Y,
                256,
                256 + 32 * k,
                40.0,
            );
            (camera, positions.clone(), triangles.clone(), normals.clone())
        })
        .collect();
    for seed in 0..4 {
        let (camera, v, f) = random_scene(seed, 64);
        let mut rng = SplitMix64::new(seed);
        let attr = (0..v.len() * 4).map(|_| rng.range(-1.0, 1.0)).collect();
        scenes.push((camera, v, f, attr));
    }
    let (fan, fan_triangles) = degenerate_fan();
    let fan_camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 24, 24, 50.0);
    scenes.push((fan_camera, fan.clone(), fan_triangles, vec![0.5; fan.len()]));
    scenes
}

#[test]
fn wgpu_rasterize_and_interpolate_match_the_cpu() {
    use lifelike_core::field::gpu::GpuContext;
    use lifelike_core::render::diff_gpu::GpuRasterizer;
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("the wgpu rasterizer test needs a GPU adapter: {e}"));
    let gpu = GpuRasterizer::new(&ctx);
    let scenes = gpu_scenes();
    let (mut pixels, mut same, mut worst_attr, mut worst_depth) = (0usize, 0usize, 0.0f32, 0.0f32);
    for (camera, v, f, attr) in &scenes {
        let channels = attr.len() / v.len();
        let cpu = diff::rasterize(camera, v, f).unwrap();
        let p: Vec<V3<f32>> = diff::to_arrays(v);
        let frame = Frame::new(camera, &p, f, &cpu).unwrap();
        let cpu_attr = frame.interpolate(attr, channels).unwrap();
        let cpu_depth = frame.depth();
        let g = gpu.rasterize(camera, v, f).unwrap();
        let gr = g.read();
        let gpu_attr = g.interpolate(attr, channels).unwrap();
        assert!(gpu_attr.iter().any(|&a| a != 0.0), "the GPU interpolated nothing");
        pixels += cpu.triangle.len();
        for i in 0..cpu.triangle.len() {
            if gr.triangle[i] != cpu.triangle[i] {
                continue;
            }
            same += 1;
            for c in 0..channels {
                worst_attr = worst_attr.max((gpu_attr[i * channels + c] - cpu_attr[i * channels + c]).abs());
            }
            if cpu.triangle[i] != NO_TRIANGLE {
                worst_depth = worst_depth.max((gr.depth[i] - cpu_depth[i]).abs() / cpu_depth[i]);
            }
        }
        assert!(cpu.triangle.iter().any(|&t| t != NO_TRIANGLE));
    }
    let agree = same as f64 / pixels as f64;
    eprintln!(
        "wgpu ({}) vs CPU: {} of {pixels} pixels with the same triangle ({:.4}%), attributes within {worst_attr:.1e}, depth within {worst_depth:.1e} relative",
        ctx.adapter_name(),
        same,
        100.0 * agree
    );
    assert!(agree >= 0.9999, "same triangle on {:.5}% of pixels", 100.0 * agree);
    assert!(worst_attr <= 1e-5, "attributes differ by {worst_attr}");
    assert!(worst_depth <= 1e-5, "depth differs by {worst_depth} relative");
}

/// Worst |gpu − cpu| over max(|cpu|, 1e-2 · max |cpu|): relative, with a floor for entries far below the
/// largest, which are sums of larger terms cancelling (there summation order alone moves the f32 result by a
/// few ulps of the terms; the GPU's atomic adds run in any order).
fn worst_relative(gpu: &[f32], cpu: &[f32]) -> f32 {
    assert_eq!(gpu.len(), cpu.len());
    let top = cpu.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    let floor = (1e-2 * top).max(f32::MIN_POSITIVE);
    gpu.iter().zip(cpu).fold(0.0f32, |m, (g, c)| {
        assert!(g.is_finite(), "non-finite GPU gradient");
        m.max((g - c).abs() / c.abs().max(floor))
    })
}

/// ‖gpu − cpu‖ / ‖cpu‖ over the whole gradient.
fn normwise(gpu: &[f32], cpu: &[f32]) -> f64 {
    let (d, n) = gpu
        .iter()
        .zip(cpu)
        .fold((0.0f64, 0.0f64), |(d, n), (&g, &c)| (d + (g as f64 - c as f64).powi(2), n + (c as f64).powi(2)));
    if n == 0.0 { d.sqrt() } else { (d / n).sqrt() }
}

#[test]
fn wgpu_interpolate_backward_matches_the_cpu() {
    use lifelike_core::field::gpu::GpuContext;
    use lifelike_core::render::diff_gpu::GpuRasterizer;
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("the wgpu rasterizer test needs a GPU adapter: {e}"));
    let gpu = GpuRasterizer::new(&ctx);
    let (mut worst_attr, mut worst_pos, mut worst_bary) = (0.0f32, 0.0f32, 0.0f32);
    let mut worst_norm = 0.0f64;
    for (s, (camera, v, f, attr)) in gpu_scenes().iter().enumerate() {
        let channels = attr.len() / v.len();
        let g = gpu.rasterize(camera, v, f).unwrap();
        // The CPU reference on the GPU's rasterization, so that both sum over the same pixels.
        let gr = g.read();
        let p: Vec<V3<f32>> = diff::to_arrays(v);
        let frame = Frame::new(camera, &p, f, &gr).unwrap();
        let mut rng = SplitMix64::new(100 + s as u64);
        let mut grad_out: Vec<f32> = (0..frame.pixels() * channels).map(|_| rng.range(-1.0, 1.0)).collect();
        // Non-finite upstream gradients on a few covered pixels: dropped by both, never spread.
        for (k, i) in (0..frame.pixels()).filter(|&i| gr.triangle[i] != NO_TRIANGLE).step_by(997).take(3).enumerate() {
            grad_out[i * channels] = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY][k];
        }
        let (cpu_attr, cpu_bary) = frame.interpolate_backward(attr, channels, &grad_out).unwrap();
        let cpu_pos = frame.barycentric_backward(&cpu_bary).unwrap();
        let out = g.interpolate_backward(attr, channels, &grad_out).unwrap();
        if s < 7 {
            assert!(cpu_pos.iter().any(|g| g.iter().any(|&x| x != 0.0)), "scene {s}: no position gradient");
        }
        worst_attr = worst_attr.max(worst_relative(&out.attributes, &cpu_attr));
        worst_pos = worst_pos.max(worst_relative(&out.positions.concat(), &cpu_pos.concat()));
        worst_norm = worst_norm
            .max(normwise(&out.attributes, &cpu_attr))
            .max(normwise(&out.positions.concat(), &cpu_pos.concat()));
        worst_bary = worst_bary.max(worst_relative(&out.barycentric.concat(), &cpu_bary.concat()));
    }
    // The empty mesh: defined, zero-sized results.
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 16, 16, 50.0);
    let g = gpu.rasterize(&camera, &[], &[]).unwrap();
    let out = g.interpolate_backward(&[], 2, &vec![1.0; 16 * 16 * 2]).unwrap();
    assert!(out.attributes.is_empty() && out.positions.is_empty());
    assert!(out.barycentric.iter().all(|b| *b == [0.0; 3]));
    eprintln!(
        "wgpu ({}) vs CPU interpolate backward: attributes within {worst_attr:.1e}, positions {worst_pos:.1e}, \
         barycentrics {worst_bary:.1e} relative (entries over max(|cpu|, 1% of the largest)); norm-wise {worst_norm:.1e}",
        ctx.adapter_name()
    );
    assert!(worst_norm <= 1e-5, "gradients differ by {worst_norm} norm-wise");
    assert!(worst_attr <= 1e-4, "attribute gradients differ by {worst_attr} relative");
    assert!(worst_pos <= 1e-4, "position gradients differ by {worst_pos} relative");
    assert!(worst_bary <= 1e-5, "barycentric gradients differ by {worst_bary} relative");
}

#[test]
fn wgpu_antialias_matches_the_cpu() {
    use lifelike_core::field::gpu::GpuContext;
    use lifelike_core::render::diff_gpu::GpuRasterizer;
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("the wgpu rasterizer test needs a GPU adapter: {e}"));
    let gpu = GpuRasterizer::new(&ctx);
    let (mut worst, mut pairs, mut values) = (0.0f32, 0usize, 0usize);
    let (mut worst_color, mut worst_pos) = (0.0f32, 0.0f32);
    let mut scenes = gpu_scenes();
    // The body split 1:4 at 96²: triangles smaller than pixels, so the walk crosses several per pair.
    let (bv, bf) = body();
    let (dv, df) = subdivide(&bv, &bf);
    let camera = Camera::look_at(Vec3::new(0.4, 1.0, 2.6), Vec3::new(0.0, 0.9, 0.0), Vec3::Y, 96, 96, 40.0);
    let dn = diff::vertex_normals(&diff::to_arrays::<f32>(&dv), &df).concat();
    scenes.push((camera, dv, df, dn));
    for (s, (camera, v, f, attr)) in scenes.iter().enumerate() {
        let channels = attr.len() / v.len();
        let g = gpu.rasterize(camera, v, f).unwrap();
        // The CPU on the GPU's rasterization (ids and depths), so that both see the same visibility.
        let gr = g.read();
        let p: Vec<V3<f32>> = diff::to_arrays(v);
        let frame = Frame::new(camera, &p, f, &gr).unwrap();
        let topology = Topology::new(f);
        // The interpolated attributes with the coverage as one more channel (the mask).
        let img = frame.interpolate(attr, channels).unwrap();
        let cover = frame.coverage();
        let color: Vec<f32> =
            img.chunks_exact(channels).zip(&cover).flat_map(|(c, &m)| c.iter().copied().chain([m])).collect();
        let (cpu, cpu_pairs) = frame.antialias(&topology, &color, channels + 1).unwrap();
        let aa = g.antialias(&gpu.topology(&topology), &color, channels + 1).unwrap();
        let out = aa.read();
        assert_eq!(aa.pair_count(), cpu_pairs.len(), "scene {s}: pair counts differ");
        if s != 7 {
            assert!(!cpu_pairs.is_empty(), "scene {s}: nothing antialiased");
        }
        // Pairs whose edge belongs to neither pixel's triangle: found by the walk.
        let has_edge = |px: u32, e: [u32; 2]| {
            let t = gr.triangle[px as usize];
            t != NO_TRIANGLE && e.iter().all(|v| f[t as usize].contains(v))
        };
        let walked = cpu_pairs.iter().filter(|p| !has_edge(p.dst, p.edge) && !has_edge(p.src, p.edge)).count();
        if s == scenes.len() - 1 {
            assert!(walked > 0, "the dense mesh's pairs were all found without a walk");
            eprintln!("dense mesh: {walked} of {} pairs found by walking", cpu_pairs.len());
        }
        pairs += cpu_pairs.len();
        values += out.len();
        worst = out.iter().zip(&cpu).fold(worst, |m, (a, b)| m.max((a - b).abs()));
        let mut rng = SplitMix64::new(200 + s as u64);
        let grad_out: Vec<f32> = (0..color.len()).map(|_| rng.range(-1.0, 1.0)).collect();
        let (cpu_gc, cpu_gp) = frame.antialias_backward(&cpu_pairs, &color, channels + 1, &grad_out).unwrap();
        let (gpu_gc, gpu_gp) = aa.backward(&grad_out).unwrap();
        worst_color = worst_color.max(worst_relative(&gpu_gc, &cpu_gc));
        worst_pos = worst_pos.max(worst_relative(&gpu_gp.concat(), &cpu_gp.concat()));
        if s != 7 {
            assert!(cpu_gp.iter().any(|g| g.iter().any(|&x| x != 0.0)), "scene {s}: no silhouette gradient");
        }
    }
    // The empty mesh: the image unchanged, no gradient.
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 16, 16, 50.0);
    let g = gpu.rasterize(&camera, &[], &[]).unwrap();
    let aa = g.antialias(&gpu.topology(&Topology::new(&[])), &vec![0.25; 16 * 16], 1).unwrap();
    assert!(aa.read().iter().all(|&c| c == 0.25) && aa.pair_count() == 0);
    let (gc, gp) = aa.backward(&vec![1.0; 16 * 16]).unwrap();
    assert!(gc.iter().all(|&c| c == 1.0) && gp.is_empty());
    eprintln!(
        "wgpu ({}) vs CPU antialias: {pairs} pairs, {values} values within {worst:.1e}; backward: colour \
         gradients within {worst_color:.1e}, position gradients {worst_pos:.1e} relative",
        ctx.adapter_name()
    );
    assert!(worst <= 1e-5, "antialiased colours differ by {worst}");
    assert!(worst_color <= 1e-4, "colour gradients differ by {worst_color} relative");
    assert!(worst_pos <= 1e-4, "position gradients differ by {worst_pos} relative");
}

#[test]
fn wgpu_frames_reuse_their_buffers_and_a_reused_buffer_gives_the_same_result() {
    use lifelike_core::field::gpu::GpuContext;
    use lifelike_core::render::diff_gpu::GpuRasterizer;
    let ctx = GpuContext::new().unwrap_or_else(|e| panic!("the wgpu rasterizer test needs a GPU adapter: {e}"));
    let gpu = GpuRasterizer::new(&ctx);
    let (v, f) = body();
    let camera = Camera::look_at(Vec3::new(0.4, 1.0, 2.6), Vec3::new(0.0, 0.9, 0.0), Vec3::Y, 160, 192, 40.0);
    // One optimisation step's device work: rasterize, read back, antialias the coverage, its backward.
    let step = |v: &[Vec3], f: &[[u32; 3]]| {
        let g = gpu.rasterize(&camera, v, f).unwrap();
        let raster = g.read();
        let p: Vec<V3<f32>> = diff::to_arrays(v);
        let cover = Frame::new(&camera, &p, f, &raster).unwrap().coverage();
        let aa = g.antialias(&gpu.topology(&Topology::new(f)), &cover, 1).unwrap();
        let image = aa.read();
        let grad: Vec<f32> = image.iter().map(|c| c - 0.5).collect();
        let (_, d_positions) = aa.backward(&grad).unwrap();
        (raster.triangle, image, d_positions)
    };
    let first = step(&v, &f);
    let created = ctx.buffers_created();
    let again = step(&v, &f);
    assert_eq!(ctx.buffers_created(), created, "a second step of the same size allocated buffers");
    // A smaller mesh (half the triangles, moved) takes the same, larger buffers; the first mesh after it must not
    // see what it left in them.
    let moved: Vec<Vec3> = v.iter().map(|p| *p + Vec3::new(0.05, -0.02, 0.0)).collect();
    let half = &f[..f.len() / 2];
    let other = step(&moved, half);
    assert_eq!(ctx.buffers_created(), created, "a smaller mesh allocated buffers");
    let after = step(&v, &f);
    assert_ne!(other.1, first.1);
    for run in [&again, &after] {
        assert_eq!(run.0, first.0, "triangle ids differ on reused buffers");
        assert_eq!(run.1, first.1, "antialiased coverage differs on reused buffers");
        // The position gradients are scattered with a float add in a varying order: equal to rounding.
        let worst = worst_relative(&run.2.concat(), &first.2.concat());
        assert!(worst <= 1e-4, "position gradients differ by {worst} relative on reused buffers");
    }
    assert!(first.2.iter().any(|g| g.iter().any(|&x| x != 0.0)), "no silhouette gradient");
}
