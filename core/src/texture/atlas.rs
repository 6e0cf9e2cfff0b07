//! A UV atlas for a reconstructed surface, whose topology is new for every guest: charts of connected triangles
//! that face one of the six axis directions, each projected orthographically along its axis, split wherever the
//! projection would fold one part of the surface over another, then shelf-packed into the square texture with
//! gutters between them.
//!
//! Stretch is bounded by construction: a triangle joins an axis only when |n · axis| >= [`MIN_AXIS_COSINE`], so
//! its projection shrinks it by at most 1 / MIN_AXIS_COSINE along one direction and not at all along the other.

use crate::render::raster::{NO_TRIANGLE, for_each_covered_pixel};
use crate::topology::EdgeTable;
use glam::{Vec2, Vec3};
use std::collections::HashMap;

/// Cosine between a triangle's (smoothed) normal and its chart's axis, at least (60 degrees: stretch <= 2 along one
/// axis for a triangle that lies in its smoothed surface; slivers of a bumpy surface can exceed it).
pub const MIN_AXIS_COSINE: f32 = 0.5;
/// Texels between charts (and at the border), later filled by dilation so bilinear and mip-mapped lookups at a
/// chart's border read its own colour (4 texels keep two mip levels clean).
pub const GUTTER: u32 = 4;
/// Cell of the fold test in metres: finer than a texel of any atlas the booth bakes.
const FOLD_CELL: f32 = 0.0015;
/// Charts of fewer triangles are merged into their neighbours where the stretch bound allows.
const SMALL_CHART: usize = 40;
/// Neighbour-averaging passes of the vertex normals that choose each triangle's axis.
const LABEL_SMOOTHING: usize = 4;

const AXES: [Vec3; 6] = [Vec3::X, Vec3::NEG_X, Vec3::Y, Vec3::NEG_Y, Vec3::Z, Vec3::NEG_Z];

#[derive(Clone, Debug)]
pub struct Atlas {
    pub size: u32,
    /// Per triangle, the UV of each corner in [0, 1]^2 (texel = uv * size, origin at the top left as in glTF).
    pub corner_uv: Vec<[Vec2; 3]>,
    pub chart_of_triangle: Vec<u32>,
    pub charts: usize,
    /// The one scale of every chart: texels per metre of surface.
    pub texels_per_metre: f32,
}

/// The two in-plane directions of an axis's projection.
fn plane_of(axis: usize) -> (Vec3, Vec3) {
    let a = AXES[axis];
    let u = if a.x.abs() > 0.5 { Vec3::Z } else { Vec3::X };
    let v = a.cross(u).normalize();
    (a.cross(v).normalize(), v)
}

fn project(axis: usize, p: Vec3) -> Vec2 {
    let (u, v) = plane_of(axis);
    Vec2::new(p.dot(u), p.dot(v))
}

/// Builds the atlas of `positions`/`triangles` for a `size`-texel square texture.
pub fn build_atlas(positions: &[Vec3], triangles: &[[u32; 3]], size: u32) -> Atlas {
    // Labels follow the surface's smoothed normals: the decimated surface of the geometry stage has slivers and
    // bumps whose own normals would make one-triangle charts.
    let vertex_normals = crate::mesh::smoothed_vertex_normals(positions, triangles, LABEL_SMOOTHING);
    let normals: Vec<Vec3> = triangles
        .iter()
        .map(|t| t.iter().map(|&v| vertex_normals[v as usize]).sum::<Vec3>().normalize_or_zero())
        .collect();
    let best_axis = |n: Vec3| (0..6).max_by(|&a, &b| n.dot(AXES[a]).total_cmp(&n.dot(AXES[b]))).unwrap();
    let mut axis: Vec<usize> = normals.iter().map(|&n| best_axis(n)).collect();

    // Neighbours across each edge (none on a boundary).
    let neighbours: Vec<Vec<u32>> = EdgeTable::of(triangles)
        .neighbours()
        .iter()
        .map(|n| n.iter().copied().filter(|&o| o != NO_TRIANGLE).collect())
        .collect();

    // A triangle alone among neighbours of another axis joins them when it faces that axis well enough: fewer,
    // larger charts, so fewer seams and less gutter.
    for _ in 0..3 {
        let mut changed = false;
        for t in 0..triangles.len() {
            let mut count: HashMap<usize, u32> = HashMap::new();
            for &o in &neighbours[t] {
                *count.entry(axis[o as usize]).or_default() += 1;
            }
            if let Some((&a, &k)) = count.iter().max_by_key(|(a, k)| (**k, usize::MAX - **a))
                && a != axis[t]
                && k >= 2
                && normals[t].dot(AXES[a]) >= MIN_AXIS_COSINE
            {
                axis[t] = a;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }

    // Charts; then the triangles of small charts (fragments of a bumpy surface) move to a neighbouring chart's
    // axis where they face it well enough, and the charts are made again.
    let (mut chart, mut chart_axis) = flood_charts(positions, triangles, &axis, &neighbours);
    for _ in 0..3 {
        let mut size = vec![0usize; chart_axis.len()];
        for &c in &chart {
            size[c as usize] += 1;
        }
        let mut moved = 0;
        for t in 0..triangles.len() {
            if size[chart[t] as usize] >= SMALL_CHART {
                continue;
            }
            let best = neighbours[t]
                .iter()
                .filter(|&&o| chart[o as usize] != chart[t] && size[chart[o as usize] as usize] >= SMALL_CHART)
                .map(|&o| chart_axis[chart[o as usize] as usize])
                .filter(|&a| normals[t].dot(AXES[a]) >= MIN_AXIS_COSINE)
                .max_by(|&a, &b| normals[t].dot(AXES[a]).total_cmp(&normals[t].dot(AXES[b])));
            if let Some(a) = best
                && a != axis[t]
            {
                axis[t] = a;
                moved += 1;
            }
        }
        if moved == 0 {
            break;
        }
        (chart, chart_axis) = flood_charts(positions, triangles, &axis, &neighbours);
    }

    // Charts that fill little of their box (an A-pose front: arms out to the sides) are cut across their longer
    // side at the median, so the shelf packing wastes less of the texture.
    let chart = split_loose_charts(positions, triangles, chart, &mut chart_axis);
    // Chart extents in metres.
    let n = chart_axis.len();
    let mut lo = vec![Vec2::splat(f32::INFINITY); n];
    let mut hi = vec![Vec2::splat(f32::NEG_INFINITY); n];
    let projected: Vec<[Vec2; 3]> = triangles
        .iter()
        .enumerate()
        .map(|(t, tri)| tri.map(|v| project(chart_axis[chart[t] as usize], positions[v as usize])))
        .collect();
    for (t, p) in projected.iter().enumerate() {
        let c = chart[t] as usize;
        for q in p {
            lo[c] = lo[c].min(*q);
            hi[c] = hi[c].max(*q);
        }
    }
    // Charts lie with their longer side along the shelves (a transpose: a mirror image in UV space, which a
    // colour texture does not mind), so the shelves are as low as they can be.
    let transposed: Vec<bool> = (0..n).map(|c| hi[c].y - lo[c].y > hi[c].x - lo[c].x).collect();
    let extent: Vec<Vec2> = (0..n)
        .map(|c| {
            let e = (hi[c] - lo[c]).max(Vec2::ZERO);
            if transposed[c] { Vec2::new(e.y, e.x) } else { e }
        })
        .collect();

    // The largest scale at which the shelf packing fits.
    let (mut low, mut high) = (1.0f32, 1.0e5f32);
    let mut best = pack(&extent, low, size).map(|o| (low, o));
    for _ in 0..40 {
        let mid = (low * high).sqrt();
        match pack(&extent, mid, size) {
            Some(o) => {
                best = Some((mid, o));
                low = mid;
            }
            None => high = mid,
        }
        if high / low < 1.002 {
            break;
        }
    }
    let (scale, origins) = best.unwrap_or((1.0, vec![Vec2::ZERO; n]));
    let corner_uv = projected
        .iter()
        .enumerate()
        .map(|(t, p)| {
            let c = chart[t] as usize;
            p.map(|q| {
                let local = q - lo[c];
                let local = if transposed[c] { Vec2::new(local.y, local.x) } else { local };
                (origins[c] + local * scale) / size as f32
            })
        })
        .collect();
    Atlas { size, corner_uv, chart_of_triangle: chart, charts: n, texels_per_metre: scale }
}

/// Charts by flood fill over same-axis neighbours; a triangle whose projection lands on cells the chart already
/// covers (another part of the surface behind or in front) is left for a later chart.
fn flood_charts(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    axis: &[usize],
    neighbours: &[Vec<u32>],
) -> (Vec<u32>, Vec<usize>) {
    let mut chart = vec![u32::MAX; triangles.len()];
    let mut charts = 0u32;
    let mut chart_axis = Vec::new();
    for seed in 0..triangles.len() {
        if chart[seed] != u32::MAX {
            continue;
        }
        let id = charts;
        charts += 1;
        chart_axis.push(axis[seed]);
        let mut occupied: HashMap<(i32, i32), u32> = HashMap::new();
        let mut stack = vec![seed as u32];
        let mut queued = std::collections::HashSet::new();
        queued.insert(seed as u32);
        while let Some(t) = stack.pop() {
            let t = t as usize;
            if chart[t] != u32::MAX {
                continue;
            }
            let tri = triangles[t];
            let p = tri.map(|v| project(axis[t], positions[v as usize]) / FOLD_CELL);
            let mut cells = Vec::new();
            let lo = p[0].min(p[1]).min(p[2]).floor();
            let shifted = p.map(|q| q - lo);
            let hi = p[0].max(p[1]).max(p[2]) - lo;
            for_each_covered_pixel(shifted, hi.x.ceil() as u32 + 1, hi.y.ceil() as u32 + 1, |x, y, _| {
                cells.push((x as i32 + lo.x as i32, y as i32 + lo.y as i32));
            });
            let folds = cells
                .iter()
                .any(|c| occupied.get(c).is_some_and(|&o| !triangles[o as usize].iter().any(|v| tri.contains(v))));
            if folds {
                queued.remove(&(t as u32));
                continue;
            }
            chart[t] = id;
            for c in cells {
                occupied.entry(c).or_insert(t as u32);
            }
            for &o in &neighbours[t] {
                if chart[o as usize] == u32::MAX && axis[o as usize] == axis[t] && queued.insert(o) {
                    stack.push(o);
                }
            }
        }
    }

    (chart, chart_axis)
}

fn split_loose_charts(
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    mut chart: Vec<u32>,
    chart_axis: &mut Vec<usize>,
) -> Vec<u32> {
    for _ in 0..4 {
        let n = chart_axis.len();
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (t, &c) in chart.iter().enumerate() {
            members[c as usize].push(t);
        }
        let mut split_any = false;
        for c in 0..n {
            if members[c].len() < 200 {
                continue;
            }
            let a = chart_axis[c];
            let (mut lo, mut hi, mut area) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY), 0.0f32);
            let centroids: Vec<Vec2> = members[c]
                .iter()
                .map(|&t| {
                    let p = triangles[t].map(|v| project(a, positions[v as usize]));
                    for q in p {
                        lo = lo.min(q);
                        hi = hi.max(q);
                    }
                    area += 0.5 * (p[1] - p[0]).perp_dot(p[2] - p[0]).abs();
                    (p[0] + p[1] + p[2]) / 3.0
                })
                .collect();
            let extent = hi - lo;
            if area >= 0.5 * extent.x * extent.y {
                continue;
            }
            let along = |q: Vec2| if extent.x >= extent.y { q.x } else { q.y };
            let mut keys: Vec<f32> = centroids.iter().map(|&q| along(q)).collect();
            keys.sort_by(f32::total_cmp);
            let median = keys[keys.len() / 2];
            let new = chart_axis.len() as u32;
            chart_axis.push(a);
            for (&t, &q) in members[c].iter().zip(&centroids) {
                if along(q) > median {
                    chart[t] = new;
                }
            }
            split_any = true;
        }
        if !split_any {
            break;
        }
    }
    chart
}

/// Shelf packing of the charts' boxes at `scale` texels per metre: tallest first, left to right, a new shelf when
/// a row is full. Returns each chart's texel origin (inside its gutter), or None when they do not fit.
fn pack(extent: &[Vec2], scale: f32, size: u32) -> Option<Vec<Vec2>> {
    let g = GUTTER as f32;
    let boxes: Vec<Vec2> = extent.iter().map(|e| (*e * scale).ceil() + Vec2::splat(2.0 * g + 1.0)).collect();
    let mut order: Vec<usize> = (0..extent.len()).collect();
    order.sort_by(|&a, &b| boxes[b].y.total_cmp(&boxes[a].y).then(a.cmp(&b)));
    let side = size as f32;
    let mut origins = vec![Vec2::ZERO; extent.len()];
    let (mut x, mut y, mut shelf) = (0.0f32, 0.0f32, 0.0f32);
    for c in order {
        let b = boxes[c];
        if b.x > side {
            return None;
        }
        if x + b.x > side {
            y += shelf;
            x = 0.0;
            shelf = 0.0;
        }
        if y + b.y > side {
            return None;
        }
        origins[c] = Vec2::new(x + g, y + g);
        x += b.x;
        shelf = shelf.max(b.y);
    }
    Some(origins)
}

impl Atlas {
    /// The texture of a colour given per surface point (triangle, barycentrics), gutters dilated.
    pub fn bake(&self, colours: &[(u32, Vec3)]) -> crate::image::LinearImage {
        let mut image = crate::image::LinearImage::new(self.size, self.size, Vec3::ZERO);
        let mut filled = vec![false; (self.size * self.size) as usize];
        for &(texel, c) in colours {
            image.pixels[texel as usize] = c;
            filled[texel as usize] = true;
        }
        fill_from_nearest(&mut image, &filled);
        image
    }

    /// Every texel whose centre lies in a triangle's UV footprint: (texel index, triangle, barycentrics).
    pub fn texels(&self) -> Vec<(u32, u32, [f32; 3])> {
        let s = self.size as f32;
        let mut out = Vec::new();
        for (t, uv) in self.corner_uv.iter().enumerate() {
            for_each_covered_pixel(uv.map(|q| q * s), self.size, self.size, |x, y, w| {
                out.push((y * self.size + x, t as u32, w));
            });
        }
        out
    }

    /// Share of the surface area whose stretch (surface area per UV area at the atlas's scale) is within `bound`:
    /// what a viewer sees, where [`Atlas::worst_stretch`] is set by marching tets' sub-millimetre slivers.
    pub fn area_within_stretch(&self, positions: &[Vec3], triangles: &[[u32; 3]], bound: f32) -> f32 {
        let metres_per_uv = self.size as f32 / self.texels_per_metre;
        let (mut within, mut all) = (0.0f64, 0.0f64);
        for (tri, uv) in triangles.iter().zip(&self.corner_uv) {
            let [a, b, c] = tri.map(|v| positions[v as usize]);
            let area3 = 0.5 * (b - a).cross(c - a).length();
            let area2 = 0.5 * ((uv[1] - uv[0]) * metres_per_uv).perp_dot((uv[2] - uv[0]) * metres_per_uv).abs();
            all += area3 as f64;
            if area3 <= bound * area2 * 1.0001 {
                within += area3 as f64;
            }
        }
        if all > 0.0 { (within / all) as f32 } else { 1.0 }
    }

    /// Largest stretch of any triangle: its UV area per surface area, relative to the atlas's scale, inverted
    /// (1 = no stretch; the projection only shrinks).
    pub fn worst_stretch(&self, positions: &[Vec3], triangles: &[[u32; 3]]) -> f32 {
        let s = self.size as f32 / self.texels_per_metre;
        triangles
            .iter()
            .zip(&self.corner_uv)
            .filter_map(|(tri, uv)| {
                let [a, b, c] = tri.map(|v| positions[v as usize]);
                let area3 = 0.5 * (b - a).cross(c - a).length();
                let area2 = 0.5 * ((uv[1] - uv[0]) * s).perp_dot((uv[2] - uv[0]) * s).abs();
                (area3 > 1e-10).then(|| area3 / area2.max(1e-20))
            })
            .fold(1.0, f32::max)
    }
}

/// Every empty texel takes the colour of the nearest filled one (breadth-first from all filled texels at once),
/// so bilinear lookups and mip levels at any chart border read only that chart's colours.
pub fn fill_from_nearest(image: &mut crate::image::LinearImage, filled: &[bool]) {
    let (w, h) = (image.width as usize, image.height as usize);
    let mut done = filled.to_vec();
    let mut queue: std::collections::VecDeque<usize> = (0..w * h).filter(|&i| done[i]).collect();
    while let Some(i) = queue.pop_front() {
        let (x, y) = (i % w, i / w);
        let c = image.pixels[i];
        for (nx, ny) in [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)] {
            if nx < w && ny < h && !done[ny * w + nx] {
                done[ny * w + nx] = true;
                image.pixels[ny * w + nx] = c;
                queue.push_back(ny * w + nx);
            }
        }
    }
}
