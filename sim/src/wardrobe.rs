//! Garments with real hanging geometry: skirts, dresses, open coats, loose trousers and hair volume that the
//! parametric body cannot explain. Each garment is built in the bind pose around the dressed body, as closed
//! shells with thickness, skinned to the body's bones and posed with it.
//!
//! Two primitives make every garment: a ring grid fitted around an axis (tubes and open sheets: skirts, trouser
//! legs, sleeves, the coat's body, long hair) and a thickened body patch (hair cap, the coat's shoulders).

use glam::{Affine3A, Vec3};
use lifelike_core::body::BodyModel;
use lifelike_core::mesh::vertex_normals;
use lifelike_core::rng::SplitMix64;
use std::collections::HashMap;
use std::f32::consts::{PI, TAU};

/// What a simulated guest wears over the displaced fitted layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Wardrobe {
    /// The fitted layers only (skin displaced along normals): a body the parametric model can explain.
    Fitted,
    /// A knee-length flared skirt hanging from the hips.
    Skirt,
    /// The skirt joined to a strapless fitted top.
    Dress,
    /// A long coat open at the front, hanging to mid-thigh, with sleeves.
    Coat,
    /// Wide trouser legs hanging from the hips to the ankles.
    LooseTrousers,
    /// Hair volume: a thick cap over the skull and the back of the head and hair down to the shoulders.
    Hair,
}

impl Wardrobe {
    pub const ALL: [Wardrobe; 6] =
        [Wardrobe::Fitted, Wardrobe::Skirt, Wardrobe::Dress, Wardrobe::Coat, Wardrobe::LooseTrousers, Wardrobe::Hair];

    pub fn name(self) -> &'static str {
        match self {
            Wardrobe::Fitted => "fitted",
            Wardrobe::Skirt => "skirt",
            Wardrobe::Dress => "dress",
            Wardrobe::Coat => "coat",
            Wardrobe::LooseTrousers => "loose-trousers",
            Wardrobe::Hair => "hair",
        }
    }

    pub fn from_name(name: &str) -> Option<Wardrobe> {
        Wardrobe::ALL.into_iter().find(|w| w.name() == name)
    }
}

/// One closed garment shell: bind and posed positions, each vertex skinned and tied to the body vertex whose UV
/// it takes.
#[derive(Clone, Debug)]
pub struct Garment {
    pub name: &'static str,
    pub bind_positions: Vec<Vec3>,
    /// World space, posed with the body.
    pub positions: Vec<Vec3>,
    /// Outward wound, closed (every edge shared by two triangles).
    pub triangles: Vec<[u32; 3]>,
    /// Body vertex each garment vertex derives from (its UV and skin weights).
    pub source_vertex: Vec<u32>,
    pub joints: Vec<[u8; 4]>,
    pub weights: Vec<[f32; 4]>,
    /// The outer surface of a tube (triangles) and its two end rings, which capped make the solid the tube hides.
    cover_triangles: Vec<[u32; 3]>,
    cover_rings: Vec<Vec<u32>>,
}

impl Garment {
    /// The closed solid this garment hides (a tube's outer surface capped at both ends), posed; None for garments
    /// that hide nothing (open sheets, patches).
    pub fn cover(&self) -> Option<(Vec<Vec3>, Vec<[u32; 3]>)> {
        if self.cover_rings.is_empty() {
            return None;
        }
        let mut positions = self.positions.clone();
        let mut triangles = self.cover_triangles.clone();
        for (k, ring) in self.cover_rings.iter().enumerate() {
            let centre = ring.iter().map(|&i| positions[i as usize]).sum::<Vec3>() / ring.len() as f32;
            let c = positions.len() as u32;
            positions.push(centre);
            for j in 0..ring.len() {
                let (a, b) = (ring[j], ring[(j + 1) % ring.len()]);
                // First ring is the tube's start (its cap faces back along the axis), the second its end.
                triangles.push(if k == 0 { [c, a, b] } else { [c, b, a] });
            }
        }
        Some((positions, triangles))
    }

    fn pose(&mut self, skinning: &[Affine3A]) {
        self.positions = self
            .bind_positions
            .iter()
            .zip(self.joints.iter().zip(&self.weights))
            .map(|(&p, (j, w))| (0..4).map(|k| w[k] * skinning[j[k] as usize].transform_point3(p)).sum())
            .collect();
    }
}

/// The dressed bind-pose body the garments are fitted around.
struct Body<'a> {
    model: &'a BodyModel,
    vertices: &'a [Vec3],
    normals: Vec<Vec3>,
    /// Dominant bone name of each body vertex, without the rig prefix.
    part: Vec<&'a str>,
    keypoints: Vec<Vec3>,
}

impl Body<'_> {
    fn select(&self, keep: impl Fn(usize, &str, Vec3) -> bool) -> Vec<usize> {
        (0..self.vertices.len()).filter(|&v| keep(v, self.part[v], self.vertices[v])).collect()
    }

    /// The vertex's skin weights over all bones; without `arms`, arm bones' shares are dropped (a garment off the
    /// torso next to the armpit must not lift with the arm), falling back to the upper spine.
    fn dense_weights(&self, v: usize, arms: bool) -> Vec<f32> {
        let mut w = vec![0.0; self.model.bones.len()];
        for k in 0..4 {
            let bone = self.model.skin_joints[v][k] as usize;
            let name = &self.model.bones[bone].name;
            if arms || !(is_arm(name) || name.contains("Shoulder")) {
                w[bone] += self.model.skin_weights[v][k];
            }
        }
        if w.iter().sum::<f32>() < 1e-6 {
            w[self.model.bone_index("Spine2").unwrap_or(0)] = 1.0;
        }
        w
    }
}

fn is_arm(part: &str) -> bool {
    part.contains("Arm")
        || part.contains("Hand")
        || ["Thumb", "Index", "Middle", "Ring", "Pinky"].iter().any(|f| part.contains(f))
}

fn is_leg(part: &str) -> bool {
    part.contains("UpLeg") || part.ends_with("Leg")
}

/// A grid of rings around an axis: row r at distance `length * r / (rows - 1)` along it, column c at angle
/// theta_c about it (0 = `e1`, increasing towards `e1 x axis`), periodic when the angles span the full turn.
struct Rings {
    origin: Vec3,
    axis: Vec3,
    e1: Vec3,
    length: f32,
    rows: usize,
    cols: usize,
    /// Start angle and span; a span of TAU is a closed tube.
    theta0: f32,
    span: f32,
}

/// Per grid point: inner radius and the body vertex it derives from.
type Radii = Vec<Vec<(f32, u32)>>;

impl Rings {
    fn periodic(&self) -> bool {
        self.span >= TAU - 1e-4
    }

    fn theta(&self, c: usize) -> f32 {
        if self.periodic() {
            self.theta0 + TAU * c as f32 / self.cols as f32
        } else {
            self.theta0 + self.span * c as f32 / (self.cols - 1) as f32
        }
    }

    fn e2(&self) -> Vec3 {
        self.e1.cross(self.axis)
    }

    fn radial(&self, c: usize) -> Vec3 {
        let (s, co) = self.theta(c).sin_cos();
        co * self.e1 + s * self.e2()
    }

    fn s(&self, r: usize) -> f32 {
        self.length * r as f32 / (self.rows - 1) as f32
    }

    /// The largest radial distance of the candidate vertices near each grid point (within `band` along the
    /// axis, nearest column), dilated by a column each way so a ring never passes between two samples; empty
    /// bins take their ring's nearest filled neighbour, empty rings the row above.
    fn fit(&self, body: &Body, candidates: &[usize], band: f32) -> Radii {
        let mut bins: Vec<Vec<Option<(f32, u32)>>> = vec![vec![None; self.cols]; self.rows];
        let e2 = self.e2();
        let dr = self.length / (self.rows - 1) as f32;
        for &v in candidates {
            let q = body.vertices[v] - self.origin;
            let s = q.dot(self.axis);
            let radial = q - s * self.axis;
            let radius = radial.length();
            let theta = radial.dot(e2).atan2(radial.dot(self.e1));
            let rel = (theta - self.theta0).rem_euclid(TAU);
            let c = if self.periodic() {
                (rel / TAU * self.cols as f32).round() as usize % self.cols
            } else {
                let c = (rel / self.span * (self.cols - 1) as f32).round();
                if c > (self.cols - 1) as f32 {
                    continue;
                }
                c as usize
            };
            let lo = ((s - band) / dr).ceil().max(0.0) as usize;
            let hi = ((s + band) / dr).floor();
            if hi < 0.0 {
                continue;
            }
            for row in bins.iter_mut().take(hi as usize + 1).skip(lo) {
                if row[c].is_none_or(|(r, _)| radius > r) {
                    row[c] = Some((radius, v as u32));
                }
            }
        }
        let mut out: Radii = Vec::with_capacity(self.rows);
        for r in 0..self.rows {
            let row = &bins[r];
            let filled: Vec<usize> = (0..self.cols).filter(|&c| row[c].is_some()).collect();
            let ring: Vec<(f32, u32)> = if filled.is_empty() {
                out.last().cloned().unwrap_or_else(|| vec![(0.05, 0); self.cols])
            } else {
                (0..self.cols)
                    .map(|c| {
                        let mut best: Option<(f32, u32)> = None;
                        for d in [-1i32, 0, 1] {
                            let n = c as i32 + d;
                            let n = if self.periodic() {
                                n.rem_euclid(self.cols as i32) as usize
                            } else if n < 0 || n >= self.cols as i32 {
                                continue;
                            } else {
                                n as usize
                            };
                            if let Some(x) = row[n] {
                                best = Some(best.map_or(x, |b| if x.0 > b.0 { x } else { b }));
                            }
                        }
                        best.unwrap_or_else(|| {
                            let dist = |f: usize| {
                                let d = f.abs_diff(c);
                                if self.periodic() { d.min(self.cols - d) } else { d }
                            };
                            let nearest = *filled.iter().min_by_key(|&&f| dist(f)).unwrap();
                            row[nearest].unwrap()
                        })
                    })
                    .collect()
            };
            out.push(ring);
        }
        out
    }

    /// The shell between the inner radii and `thickness` further out, skinned from the source vertices with
    /// `smooth` passes of neighbour averaging over the grid (so a skirt follows the hips, not each thigh).
    ///
    /// `anchor`: a bone and, per row, the share of the weight it takes over (a skirt hangs from the hips: the
    /// legs move its hem only part of the way, and the change from waist to hem is gradual).
    fn shell(
        &self,
        name: &'static str,
        body: &Body,
        radii: &Radii,
        thickness: f32,
        smooth: usize,
        anchor: Option<(usize, Vec<f32>)>,
    ) -> Garment {
        let (rows, cols) = (self.rows, self.cols);
        let periodic = self.periodic();
        let mut positions = Vec::with_capacity(2 * rows * cols);
        let mut source = Vec::with_capacity(2 * rows * cols);
        for layer in [0.0, thickness] {
            for (r, ring) in radii.iter().enumerate() {
                for (c, &(radius, v)) in ring.iter().enumerate() {
                    positions.push(self.origin + self.s(r) * self.axis + (radius + layer) * self.radial(c));
                    source.push(v);
                }
            }
        }
        let inner = |r: usize, c: usize| (r * cols + c % cols) as u32;
        let outer = |r: usize, c: usize| (rows * cols + r * cols + c % cols) as u32;
        let mut triangles = Vec::new();
        let mut cover_triangles = Vec::new();
        let col_pairs = if periodic { cols } else { cols - 1 };
        // Rows run along the axis and columns turn about it so that axis x tangent points outwards.
        for r in 0..rows - 1 {
            for c in 0..col_pairs {
                let o = [outer(r, c), outer(r + 1, c), outer(r + 1, c + 1), outer(r, c + 1)];
                let i = [inner(r, c), inner(r + 1, c), inner(r + 1, c + 1), inner(r, c + 1)];
                cover_triangles.push([o[0], o[1], o[2]]);
                cover_triangles.push([o[0], o[2], o[3]]);
                triangles.push([i[0], i[2], i[1]]);
                triangles.push([i[0], i[3], i[2]]);
            }
        }
        triangles.extend_from_slice(&cover_triangles);
        for c in 0..col_pairs {
            // Start rim faces back along the axis, end rim forwards.
            triangles.push([inner(0, c), outer(0, c), outer(0, c + 1)]);
            triangles.push([inner(0, c), outer(0, c + 1), inner(0, c + 1)]);
            let e = rows - 1;
            triangles.push([inner(e, c), outer(e, c + 1), outer(e, c)]);
            triangles.push([inner(e, c), inner(e, c + 1), outer(e, c + 1)]);
        }
        if !periodic {
            let e = cols - 1;
            for r in 0..rows - 1 {
                triangles.push([inner(r, 0), inner(r + 1, 0), outer(r + 1, 0)]);
                triangles.push([inner(r, 0), outer(r + 1, 0), outer(r, 0)]);
                triangles.push([inner(r, e), outer(r + 1, e), inner(r + 1, e)]);
                triangles.push([inner(r, e), outer(r, e), outer(r + 1, e)]);
            }
        }
        let cover_rings = if periodic {
            vec![(0..cols).map(|c| outer(0, c)).collect(), (0..cols).map(|c| outer(rows - 1, c)).collect()]
        } else {
            cover_triangles.clear();
            Vec::new()
        };
        // Skin weights on the grid, smoothed, then shared by the inner and outer layers.
        let arms = name.contains("sleeve");
        let mut grid: Vec<Vec<f32>> = (0..rows * cols).map(|i| body.dense_weights(source[i] as usize, arms)).collect();
        for _ in 0..smooth {
            grid = (0..rows * cols)
                .map(|i| {
                    let (r, c) = (i / cols, i % cols);
                    let mut neighbours = vec![i];
                    if r > 0 {
                        neighbours.push(i - cols);
                    }
                    if r + 1 < rows {
                        neighbours.push(i + cols);
                    }
                    if periodic || c > 0 {
                        neighbours.push(r * cols + (c + cols - 1) % cols);
                    }
                    if periodic || c + 1 < cols {
                        neighbours.push(r * cols + (c + 1) % cols);
                    }
                    let mut w = vec![0.0; grid[i].len()];
                    for &n in &neighbours {
                        for (a, b) in w.iter_mut().zip(&grid[n]) {
                            *a += b / neighbours.len() as f32;
                        }
                    }
                    w
                })
                .collect();
        }
        if let Some((bone, share)) = anchor {
            for (i, w) in grid.iter_mut().enumerate() {
                let a = share[i / cols];
                w.iter_mut().for_each(|x| *x *= 1.0 - a);
                w[bone] += a;
            }
        }
        let (joints, weights): (Vec<_>, Vec<_>) = grid.iter().map(|w| top_four(w)).unzip();
        Garment {
            name,
            positions: positions.clone(),
            bind_positions: positions,
            triangles,
            source_vertex: source,
            joints: [joints.clone(), joints].concat(),
            weights: [weights.clone(), weights].concat(),
            cover_triangles,
            cover_rings,
        }
    }
}

/// The four largest weights, renormalised.
fn top_four(w: &[f32]) -> ([u8; 4], [f32; 4]) {
    let mut order: Vec<usize> = (0..w.len()).collect();
    order.sort_by(|&a, &b| w[b].total_cmp(&w[a]));
    let joints: [u8; 4] = std::array::from_fn(|k| order[k] as u8);
    let mut weights: [f32; 4] = std::array::from_fn(|k| w[order[k]].max(0.0));
    let sum: f32 = weights.iter().sum();
    weights.iter_mut().for_each(|x| *x /= sum.max(1e-12));
    (joints, weights)
}

/// A patch of body triangles thickened into a closed shell between `ease` and `ease + thickness` off the skin,
/// its boundary closed by a rim.
fn body_patch(name: &'static str, body: &Body, keep: &[bool], ease: f32, thickness: f32) -> Garment {
    let tris: Vec<[u32; 3]> =
        body.model.triangles.iter().filter(|t| t.iter().all(|&v| keep[v as usize])).copied().collect();
    let mut local: HashMap<u32, u32> = HashMap::new();
    let mut source = Vec::new();
    for t in &tris {
        for &v in t {
            local.entry(v).or_insert_with(|| {
                source.push(v);
                (source.len() - 1) as u32
            });
        }
    }
    let n = source.len() as u32;
    let mut positions = Vec::with_capacity(2 * n as usize);
    for layer in [ease, ease + thickness] {
        positions.extend(source.iter().map(|&v| body.vertices[v as usize] + layer * body.normals[v as usize]));
    }
    let mut triangles = Vec::new();
    let mut edges: HashMap<(u32, u32), usize> = HashMap::new();
    for t in &tris {
        let l = t.map(|v| local[&v]);
        triangles.push([l[0] + n, l[1] + n, l[2] + n]);
        triangles.push([l[0], l[2], l[1]]);
        for k in 0..3 {
            *edges.entry((l[k], l[(k + 1) % 3])).or_default() += 1;
        }
    }
    // A directed edge without its reverse is on the patch's boundary: close it with a rim facing away.
    let mut boundary: Vec<(u32, u32)> = edges.keys().filter(|&&(a, b)| !edges.contains_key(&(b, a))).copied().collect();
    boundary.sort_unstable();
    for (a, b) in boundary {
        triangles.push([a, b, b + n]);
        triangles.push([a, b + n, a + n]);
    }
    let (j, w): (Vec<_>, Vec<_>) =
        source.iter().map(|&v| top_four(&body.dense_weights(v as usize, name == "coat-shoulders"))).unzip();
    let source_vertex = [source.clone(), source].concat();
    Garment {
        name,
        positions: positions.clone(),
        bind_positions: positions,
        triangles,
        source_vertex,
        joints: [j.clone(), j].concat(),
        weights: [w.clone(), w].concat(),
        cover_triangles: Vec::new(),
        cover_rings: Vec::new(),
    }
}

/// Garment dimensions (metres, except the angles) drawn per guest.
struct Cut {
    /// Clearance between the skin layer and a garment's inside.
    ease: f32,
    thickness: f32,
    /// Extra radius a skirt gains from the hips down to its hem.
    flare: f32,
}

const COLS: usize = 48;

/// The garments of a wardrobe kind around the dressed bind-pose model vertices (helpers included).
pub(crate) fn build(model: &BodyModel, dressed: &[Vec3], wardrobe: Wardrobe, seed: u64) -> Vec<Garment> {
    let vertices = &dressed[..model.body_vertex_count];
    let mut rng = SplitMix64::new(seed ^ 0xC10_7E5);
    let cut = Cut { ease: rng.range(0.012, 0.02), thickness: rng.range(0.006, 0.012), flare: rng.range(0.05, 0.09) };
    let body = Body {
        model,
        vertices,
        normals: vertex_normals(vertices, &model.triangles),
        part: (0..vertices.len())
            .map(|v| {
                let name = &model.bones[model.dominant_bone(v)].name;
                name.strip_prefix("mixamorig:").unwrap_or(name)
            })
            .collect(),
        keypoints: model.keypoints(dressed),
    };
    match wardrobe {
        Wardrobe::Fitted => Vec::new(),
        Wardrobe::Skirt => vec![skirt(&body, &cut, false)],
        Wardrobe::Dress => vec![skirt(&body, &cut, true)],
        Wardrobe::LooseTrousers => trousers(&body, &cut),
        Wardrobe::Coat => coat(&body, &cut, rng.range(0.22, 0.34)),
        Wardrobe::Hair => hair(&body, rng.range(0.015, 0.03)),
    }
}

/// Height of the waist band: a little above the hip keypoints.
fn waist_y(body: &Body) -> f32 {
    0.5 * (body.keypoints[11].y + body.keypoints[12].y) + 0.07
}

/// The torso's vertical axis at the hips (x centred, z mid-hip).
fn hip_axis_origin(body: &Body, y: f32) -> Vec3 {
    let mid = 0.5 * (body.keypoints[11] + body.keypoints[12]);
    Vec3::new(mid.x, y, mid.z)
}

/// A knee-length skirt from the waist, hanging straight down from the widest part of the hips and flaring to
/// the hem; with `top`, continued upwards as a fitted strapless bodice to below the arms (a dress).
fn skirt(body: &Body, cut: &Cut, top: bool) -> Garment {
    let knee = 0.5 * (body.keypoints[13].y + body.keypoints[14].y);
    hip_tube(body, cut, top, knee - 0.02, cut.flare, if top { "dress" } else { "skirt" })
}

/// A tube hanging from the waist (or from below the arms with `top`) to `hem`, flaring by `flare`.
fn hip_tube(body: &Body, cut: &Cut, top: bool, hem: f32, flare: f32, name: &'static str) -> Garment {
    let kp = &body.keypoints;
    let waist = waist_y(body);
    let hip_line = 0.5 * (kp[11].y + kp[12].y) - 0.06;
    let shoulder = 0.5 * (kp[5].y + kp[6].y);
    let start = if top { shoulder - 0.17 } else { waist };
    let length = start - hem;
    let rows = (length / 0.02).ceil() as usize + 1;
    let rings = Rings {
        origin: hip_axis_origin(body, start),
        axis: -Vec3::Y,
        e1: Vec3::Z,
        length,
        rows,
        cols: COLS,
        theta0: 0.0,
        span: TAU,
    };
    let candidates = body.select(|_, part, p| !is_arm(part) && !part.contains("Foot") && p.y > hem - 0.05);
    let mut radii = rings.fit(body, &candidates, 0.02);
    for r in 0..rows {
        let y = start - rings.s(r);
        for c in 0..COLS {
            if y < waist {
                // Hanging: never narrower than anything above it down from the waist, plus the flare.
                let above = radii[r - 1][c];
                if above.0 > radii[r][c].0 {
                    radii[r][c] = above;
                }
            }
        }
    }
    for r in 0..rows {
        let y = start - rings.s(r);
        let flare = flare * ((hip_line - y) / (hip_line - hem)).clamp(0.0, 1.0).powf(1.3);
        for c in 0..COLS {
            radii[r][c].0 += cut.ease + flare;
        }
    }
    smooth_columns(&mut radii, true, 2);
    // The hips carry the skirt: all of it at the waist, 40% at the hem.
    let hips = body.model.bone_index("Hips").unwrap_or(0);
    let share =
        (0..rows).map(|r| 1.0 - 0.6 * ((waist - (start - rings.s(r))) / (waist - hem)).clamp(0.0, 1.0)).collect();
    rings.shell(name, body, &radii, cut.thickness, 12, Some((hips, share)))
}

/// Blurs each ring's radii (never below the fitted value, so the body stays inside).
fn smooth_columns(radii: &mut Radii, periodic: bool, passes: usize) {
    for ring in radii.iter_mut() {
        let floor: Vec<f32> = ring.iter().map(|x| x.0).collect();
        let n = ring.len();
        for _ in 0..passes {
            let prev: Vec<f32> = ring.iter().map(|x| x.0).collect();
            for c in 0..n {
                let (l, r) =
                    if periodic { ((c + n - 1) % n, (c + 1) % n) } else { (c.saturating_sub(1), (c + 1).min(n - 1)) };
                ring[c].0 = (0.25 * prev[l] + 0.5 * prev[c] + 0.25 * prev[r]).max(floor[c]);
            }
        }
    }
}

/// Loose trousers: each leg a tube about the hip-to-ankle line, fitted at the waist, then hanging wide (it
/// narrows slowly and never below the leg plus a loose ease), hem above the shoe.
fn trousers(body: &Body, cut: &Cut) -> Vec<Garment> {
    let kp = &body.keypoints;
    let waist = waist_y(body);
    let mut legs = Vec::new();
    // Above the crotch each leg's tube wraps its half of the pelvis and reaches a little past the midline, so
    // the two tubes overlap there instead of leaving a slit.
    let crotch = 0.5 * (kp[11].y + kp[12].y) - 0.09;
    // The seat: one tube round the pelvis from the waist to just below the crotch, under which the legs start.
    legs.push(hip_tube(body, cut, false, crotch - 0.05, 0.0, "trouser-seat"));
    for (side, sign, hip, ankle) in [("Left", 1.0f32, kp[11], kp[15]), ("Right", -1.0, kp[12], kp[16])] {
        let top = Vec3::new(hip.x, crotch - 0.02, hip.z);
        let bottom = Vec3::new(ankle.x, ankle.y + 0.045, ankle.z);
        let axis = (bottom - top).normalize();
        let length = (bottom - top).length();
        let rows = (length / 0.02).ceil() as usize + 1;
        let e1 = (Vec3::Z - Vec3::Z.dot(axis) * axis).normalize();
        let rings = Rings { origin: top, axis, e1, length, rows, cols: COLS, theta0: 0.0, span: TAU };
        let candidates = body.select(|_, part, p| {
            !is_arm(part)
                && !part.contains("Foot")
                && !part.contains("Toe")
                && sign * p.x > -0.005
                && p.y < waist + 0.03
                && (!is_leg(part) || part.starts_with(side))
        });
        let mut radii = rings.fit(body, &candidates, 0.02);
        let fitted = radii.clone();
        let loose = cut.ease + 0.015;
        for r in 1..rows {
            for c in 0..COLS {
                let hang = radii[r - 1][c].0 - 0.010 - loose * (r == 1) as u32 as f32;
                let fitted = radii[r][c].0 + loose;
                radii[r][c] = if hang > fitted { (hang, radii[r - 1][c].1) } else { (fitted, radii[r][c].1) };
            }
        }
        radii[0].iter_mut().for_each(|x| x.0 += cut.ease);
        // Keep each leg on its own side of the body's midline so the legs hang apart below the crotch.
        for r in 0..rows {
            let centre = top + rings.s(r) * axis;
            for c in 0..COLS {
                let dir = rings.radial(c);
                if sign * dir.x < -1e-3 {
                    let limit = (sign * centre.x - 0.012) / (-sign * dir.x);
                    // Never closer to the leg than the fitted ease.
                    radii[r][c].0 = radii[r][c].0.min(limit).max(fitted[r][c].0 + cut.ease);
                }
            }
        }
        smooth_columns(&mut radii, true, 1);
        legs.push(rings.shell(
            if sign > 0.0 { "trouser-leg-left" } else { "trouser-leg-right" },
            body,
            &radii,
            cut.thickness,
            3,
            None,
        ));
    }
    legs
}

/// A long coat: the body part a sheet open at the front from below the arms to mid-thigh (fitted above the hips,
/// hanging below), a thickened patch over the shoulders and upper back, and a sleeve tube down each arm.
fn coat(body: &Body, cut: &Cut, opening: f32) -> Vec<Garment> {
    let kp = &body.keypoints;
    let shoulder = 0.5 * (kp[5].y + kp[6].y);
    let top = shoulder - 0.17;
    let hip = 0.5 * (kp[11].y + kp[12].y);
    let knee = 0.5 * (kp[13].y + kp[14].y);
    let hem = 0.5 * (hip + knee);
    let length = top - hem;
    let rows = (length / 0.02).ceil() as usize + 1;
    let cols = 44;
    let rings = Rings {
        origin: hip_axis_origin(body, top),
        axis: -Vec3::Y,
        e1: Vec3::Z,
        length,
        rows,
        cols,
        theta0: opening,
        span: TAU - 2.0 * opening,
    };
    let candidates = body.select(|_, part, p| !is_arm(part) && p.y > hem - 0.05 && p.y < top + 0.05);
    let mut radii = rings.fit(body, &candidates, 0.025);
    let hip_line = hip - 0.06;
    for r in 1..rows {
        let y = top - rings.s(r);
        for c in 0..cols {
            if y < hip + 0.05 && radii[r - 1][c].0 > radii[r][c].0 {
                radii[r][c] = radii[r - 1][c];
            }
        }
    }
    for r in 0..rows {
        let y = top - rings.s(r);
        let flare = 0.5 * cut.flare * ((hip_line - y) / (hip_line - hem)).clamp(0.0, 1.0);
        radii[r].iter_mut().for_each(|x| x.0 += cut.ease + flare);
    }
    smooth_columns(&mut radii, false, 2);
    let thickness = cut.thickness + 0.004;
    let mut coat_body = rings.shell("coat-body", body, &radii, thickness, 8, None);
    // One cloth: below the waist the coat keeps the UVs of the torso above, not the trousers'.
    carry_uv_down(&mut coat_body, body, rows, cols, |part| !part.starts_with("Spine"));
    let mut parts = vec![coat_body];

    // Shoulders and upper back: what lies above the body sheet's top, off the arms and neck, outside the
    // front opening.
    let centre = hip_axis_origin(body, 0.0);
    let keep: Vec<bool> = (0..body.vertices.len())
        .map(|v| {
            let (part, p) = (body.part[v], body.vertices[v]);
            let q = p - centre;
            let angle = q.x.atan2(q.z).abs();
            p.y > top - 0.03
                && (part.starts_with("Spine")
                    || part.contains("Shoulder")
                    || (part.ends_with("Arm") && !part.contains("Fore")))
                && !(angle < opening && q.z > 0.0)
                && p.y < shoulder + 0.06
                // Not the armpit's underside, which LBS folds into the torso when the arm comes down.
                && body.normals[v].y > -0.2
        })
        .collect();
    parts.push(body_patch("coat-shoulders", body, &keep, cut.ease, thickness));

    // Sleeve axes run from the shoulder keypoint (a little inwards, so the sleeve's top ring wraps the joint) to
    // the wrist keypoint.
    for (side, sign, shoulder_kp, wrist_kp) in [("Left", 1.0f32, kp[5], kp[9]), ("Right", -1.0, kp[6], kp[10])] {
        let from = shoulder_kp - Vec3::new(sign * 0.02, 0.0, 0.0);
        let to = wrist_kp;
        let axis = (to - from).normalize();
        let length = (to - from).length() * 0.97;
        let rows = (length / 0.02).ceil() as usize + 1;
        let e1 = (Vec3::Z - Vec3::Z.dot(axis) * axis).normalize();
        let rings = Rings { origin: from, axis, e1, length, rows, cols: 24, theta0: 0.0, span: TAU };
        // The arm itself, not the armpit's torso side that its weights also reach.
        let candidates = body.select(|_, part, p| {
            let q = p - from;
            part.ends_with("Arm") && part.starts_with(side) && (q - q.dot(axis) * axis).length() < 0.07
        });
        let mut radii = rings.fit(body, &candidates, 0.02);
        for r in 1..rows {
            for c in 0..24 {
                let hang = radii[r - 1][c].0 - 0.006;
                if hang > radii[r][c].0 {
                    radii[r][c].0 = hang;
                }
            }
        }
        radii.iter_mut().flatten().for_each(|x| x.0 += cut.ease);
        smooth_columns(&mut radii, true, 1);
        let mut sleeve = rings.shell(
            if sign > 0.0 { "coat-sleeve-left" } else { "coat-sleeve-right" },
            body,
            &radii,
            thickness,
            1,
            None,
        );
        // Cloth all the way down: a bare forearm's UV would paint the sleeve skin.
        carry_uv_down(&mut sleeve, body, rows, 24, |part| part.contains("ForeArm"));
        parts.push(sleeve);
    }
    parts
}

/// Hair volume: the scalp's hair region thickened into a cap, and hair hanging from the back of the head to the
/// shoulders (a thick sheet round the back, never closer to the head or neck than the cap).
fn hair(body: &Body, thickness: f32) -> Vec<Garment> {
    let kp = &body.keypoints;
    let keep: Vec<bool> = (0..body.vertices.len())
        .map(|v| body.part[v] == "Head" && lifelike_core::texture::Outfit::is_hair(body.vertices[v], kp))
        .collect();
    let mut parts = vec![body_patch("hair-cap", body, &keep, 0.002, thickness)];
    let eye = kp[1].y;
    let shoulder = 0.5 * (kp[5].y + kp[6].y);
    let start = eye + 0.02;
    let length = start - (shoulder + 0.03);
    let rows = (length / 0.02).ceil() as usize + 1;
    let head_centre = 0.5 * (kp[3] + kp[4]);
    let rings = Rings {
        origin: Vec3::new(head_centre.x, start, head_centre.z),
        axis: -Vec3::Y,
        e1: Vec3::Z,
        length,
        rows,
        cols: 24,
        theta0: PI - 1.2,
        span: 2.4,
    };
    let candidates = body.select(|_, part, p| !is_arm(part) && p.y > shoulder - 0.05);
    let mut radii = rings.fit(body, &candidates, 0.02);
    for r in 1..rows {
        for c in 0..24 {
            if radii[r - 1][c].0 > radii[r][c].0 {
                radii[r][c] = radii[r - 1][c];
            }
        }
    }
    // Hair colour comes from the scalp: each strand takes the UV of a hair vertex of the cap above it.
    let hair_vertices: Vec<usize> = (0..keep.len()).filter(|&v| keep[v]).collect();
    for r in 0..rows {
        for c in 0..24 {
            let dir = rings.radial(c);
            let v = *hair_vertices
                .iter()
                .max_by(|&&a, &&b| {
                    let score = |v: usize| (body.vertices[v] - head_centre).normalize_or_zero().dot(dir);
                    score(a).total_cmp(&score(b))
                })
                .unwrap();
            radii[r][c] = (radii[r][c].0 + 0.002 + thickness * 0.5, v as u32);
        }
    }
    smooth_columns(&mut radii, false, 2);
    parts.push(rings.shell("hair-long", body, &radii, thickness, 0, None));
    parts
}

/// Gives every grid vertex (both layers of a [`Rings::shell`]) whose UV source is in a part that `replace`
/// picks the UV source of the vertex above it, so a garment's colour does not change where the skin below does.
/// Skin weights stay those of the fitted source.
fn carry_uv_down(garment: &mut Garment, body: &Body, rows: usize, cols: usize, replace: impl Fn(&str) -> bool) {
    for layer in 0..2 {
        for r in 1..rows {
            for c in 0..cols {
                let i = layer * rows * cols + r * cols + c;
                if replace(body.part[garment.source_vertex[i] as usize]) {
                    garment.source_vertex[i] = garment.source_vertex[i - cols];
                }
            }
        }
    }
}

/// Poses every garment with the body's skinning matrices.
pub(crate) fn pose_all(garments: &mut [Garment], skinning: &[Affine3A]) {
    for g in garments {
        g.pose(skinning);
    }
}
