//! Albedo textures: in the body's UV space, a seeded procedural outfit for the demo and the body-prior's photo
//! projection; on the clothed surface, TeCH's texture stage ([`stage`]) with its own atlas ([`atlas`]) and
//! losses ([`losses`]).

pub mod atlas;
pub mod losses;
pub mod stage;

pub use stage::{BoothLight, Lighting, TextureInput, TextureProfile, TexturedSurface, reconstruct_texture};

use crate::body::BodyModel;
use crate::image::LinearImage;
use crate::mesh::SeamSplit;
use crate::render::raster::for_each_covered_pixel;
use crate::rng::SplitMix64;
use glam::Vec3;

/// What covers a part of the body, chosen from the bone that moves it most.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Skin,
    /// Face or hair, decided by position ([`Outfit::is_hair`]).
    Head,
    Top,
    Bottom,
    Shoes,
}

/// How a garment is coloured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Solid,
    /// Horizontal stripes of this period (metres).
    Stripes(f32),
    /// Checks of this size (metres), on the body's front plane.
    Checks(f32),
    /// A round printed emblem on the chest.
    Logo,
}

/// A seeded outfit: skin tone, hair, a patterned top, trousers and shoes, and how thick each layer is
/// (the simulator displaces the body by these to dress its subjects).
#[derive(Clone, Debug)]
pub struct Outfit {
    pub skin: Vec3,
    pub hair: Vec3,
    pub top: [Vec3; 2],
    pub bottom: Vec3,
    pub shoes: Vec3,
    pub pattern: Pattern,
    pub sleeves: bool,
    /// Layer thickness in metres: top, bottom, hair.
    pub thickness: [f32; 3],
}

impl Outfit {
    pub fn sample(seed: u64) -> Outfit {
        let mut rng = SplitMix64::new(seed);
        let skin_tones = [
            Vec3::new(0.80, 0.57, 0.45),
            Vec3::new(0.62, 0.41, 0.30),
            Vec3::new(0.42, 0.26, 0.17),
            Vec3::new(0.25, 0.15, 0.10),
            Vec3::new(0.87, 0.67, 0.56),
        ];
        let skin = skin_tones[(rng.next_u64() % skin_tones.len() as u64) as usize];
        let hair = Vec3::new(0.05, 0.035, 0.02).lerp(Vec3::new(0.55, 0.40, 0.20), rng.next_f32().powi(2));
        // Garment colours from a palette of common dyes (linear RGB), so clothes never read as skin.
        let palette = [
            Vec3::new(0.02, 0.03, 0.12),    // navy
            Vec3::new(0.45, 0.02, 0.02),    // red
            Vec3::new(0.75, 0.75, 0.72),    // off-white
            Vec3::new(0.015, 0.015, 0.015), // black
            Vec3::new(0.10, 0.13, 0.03),    // olive
            Vec3::new(0.60, 0.38, 0.02),    // mustard
            Vec3::new(0.01, 0.20, 0.20),    // teal
            Vec3::new(0.20, 0.20, 0.21),    // grey
            Vec3::new(0.05, 0.10, 0.25),    // denim
            Vec3::new(0.25, 0.05, 0.20),    // plum
        ];
        let n = palette.len() as u64;
        let first = rng.next_u64() % n;
        let top = [palette[first as usize], palette[((first + 1 + rng.next_u64() % (n - 1)) % n) as usize]];
        let bottom = palette[(rng.next_u64() % n) as usize];
        let shoes = palette[(rng.next_u64() % n) as usize] * 0.5;
        let pattern = match rng.next_u64() % 4 {
            0 => Pattern::Solid,
            1 => Pattern::Stripes(rng.range(0.04, 0.09)),
            2 => Pattern::Checks(rng.range(0.04, 0.08)),
            _ => Pattern::Logo,
        };
        let sleeves = rng.next_f32() < 0.5;
        let thickness = [rng.range(0.005, 0.015), rng.range(0.008, 0.02), rng.range(0.01, 0.03)];
        Outfit { skin, hair, top, bottom, shoes, pattern, sleeves, thickness }
    }

    pub fn region_of_bone(&self, bone: &str) -> Region {
        let b = bone.trim_start_matches("mixamorig:");
        if b.contains("Foot") || b.contains("Toe") {
            Region::Shoes
        } else if b.contains("UpLeg") || b.ends_with("Leg") || b == "Hips" {
            Region::Bottom
        } else if b.contains("ForeArm") {
            if self.sleeves { Region::Top } else { Region::Skin }
        } else if b.starts_with("Spine") || b.contains("Shoulder") || b.ends_with("Arm") {
            Region::Top
        } else if b == "Head" {
            Region::Head
        } else {
            Region::Skin // neck, hands, fingers
        }
    }

    /// Region of each body vertex, from its most influential bone.
    pub fn vertex_regions(&self, model: &BodyModel) -> Vec<Region> {
        (0..model.body_vertex_count).map(|v| self.region_of_bone(&model.bones[model.dominant_bone(v)].name)).collect()
    }

    /// Hair covers the top of the head and the back of it down to about the ears. `keypoints` are the body's
    /// (same pose as `p`, standing upright).
    pub fn is_hair(p: Vec3, keypoints: &[Vec3]) -> bool {
        let (eye_level, nose_z) = (keypoints[1].y, keypoints[0].z);
        p.y > eye_level + 0.045 || (p.y > eye_level - 0.10 && p.z < nose_z - 0.11)
    }

    /// Colour of a point of the bind-pose body in a region.
    pub fn colour_at(&self, p: Vec3, region: Region, keypoints: &[Vec3]) -> Vec3 {
        match region {
            Region::Head if Self::is_hair(p, keypoints) => self.hair,
            Region::Head | Region::Skin => self.skin,
            Region::Top => {
                let second = match self.pattern {
                    Pattern::Solid => false,
                    Pattern::Stripes(period) => (p.y / period).rem_euclid(1.0) < 0.5,
                    Pattern::Checks(size) => ((p.x / size).floor() + (p.y / size).floor()).rem_euclid(2.0) == 1.0,
                    Pattern::Logo => {
                        // A ring with a dot, centred between the shoulders and a hand below them, on the front.
                        let centre = 0.5 * (keypoints[5] + keypoints[6]) - Vec3::new(0.0, 0.12, 0.0);
                        let r = Vec3::new(p.x - centre.x, p.y - centre.y, 0.0).length();
                        p.z > centre.z && (r < 0.02 || (0.04..0.06).contains(&r))
                    }
                };
                self.top[second as usize]
            }
            Region::Bottom => self.bottom,
            Region::Shoes => self.shoes,
        }
    }
}

/// The demo's albedo: [`Outfit::sample`] baked by [`bake_outfit`].
pub fn procedural_albedo(model: &BodyModel, bind_vertices: &[Vec3], seed: u64, size: u32) -> LinearImage {
    bake_outfit(model, bind_vertices, &Outfit::sample(seed), seed, size)
}

/// Bakes an outfit into the body's UV space. `bind_vertices` are the shaped model vertices the pattern is laid
/// out on (stripes follow height); texels get a little seeded noise, like fabric.
pub fn bake_outfit(model: &BodyModel, bind_vertices: &[Vec3], outfit: &Outfit, seed: u64, size: u32) -> LinearImage {
    let vertex_region = outfit.vertex_regions(model);
    let keypoints = model.keypoints(bind_vertices);
    let split = SeamSplit::of(model);
    let mut image = LinearImage::new(size, size, Vec3::ZERO);
    let mut filled = vec![false; (size * size) as usize];
    for tri in &split.triangles {
        let corners = tri.map(|i| split.source_vertex[i as usize] as usize);
        let uv = tri.map(|i| model.uvs[split.source_uv[i as usize] as usize] * size as f32);
        let p = corners.map(|v| bind_vertices[v]);
        for_each_covered_pixel(uv, size, size, |x, y, w| {
            let point = w[0] * p[0] + w[1] * p[1] + w[2] * p[2];
            // A texel takes the region of its nearest corner, so region borders follow the mesh edges.
            let k = (0..3).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
            let noise = (hash2(x, y, seed) & 0xffff) as f32 / 65535.0 - 0.5;
            image.set(x, y, outfit.colour_at(point, vertex_region[corners[k]], &keypoints) * (1.0 + 0.06 * noise));
            filled[(y * size + x) as usize] = true;
        });
    }
    dilate_into_gutters(&mut image, &mut filled, 8);
    image
}

/// Grows the charts by `passes` texels so that bilinear and mipmapped lookups at chart borders stay on the chart's
/// colour instead of the empty background.
pub fn dilate_into_gutters(image: &mut LinearImage, filled: &mut [bool], passes: u32) {
    let (w, h) = (image.width as i64, image.height as i64);
    for _ in 0..passes {
        let mut grown = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if filled[(y * w + x) as usize] {
                    continue;
                }
                let (mut sum, mut n) = (Vec3::ZERO, 0);
                for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                    let (nx, ny) = (x + dx, y + dy);
                    if nx >= 0 && ny >= 0 && nx < w && ny < h && filled[(ny * w + nx) as usize] {
                        sum += image.pixels[(ny * w + nx) as usize];
                        n += 1;
                    }
                }
                if n > 0 {
                    grown.push(((y * w + x) as usize, sum / n as f32));
                }
            }
        }
        for (i, c) in grown {
            image.pixels[i] = c;
            filled[i] = true;
        }
    }
}

fn hash2(x: u32, y: u32, seed: u64) -> u64 {
    let mut rng = SplitMix64::new(seed ^ ((x as u64) << 32 | y as u64).wrapping_mul(0x2545_F491_4F6C_DD1D));
    rng.next_u64()
}

/// How much of the texture a photo covered.
#[derive(Clone, Debug)]
pub struct ProjectedTexture {
    pub albedo: LinearImage,
    /// Fraction of the body's texels (by count) seen in the photo.
    pub seen_fraction: f32,
}

/// The body-prior texture: the photo projected onto the fitted body where the body is seen, and a weight-free
/// fill where it is not.
///
/// A texel is seen when its point on the posed body is the nearest surface at its pixel (depth test against the
/// rasterized body), faces the camera and falls inside the person mask. An unseen texel whose pixel shows the
/// same body part from the front (the back of the torso behind its front, the inside of a sleeve) takes the photo's
/// colour there, so patterns carry round the body; the head and neck, whose front is a face, and parts not in view
/// take the mean colour of their part's seen texels.
pub fn project_photo(
    model: &BodyModel,
    posed_vertices: &[Vec3],
    camera: &crate::camera::Camera,
    photo: &LinearImage,
    mask: &crate::matte::PersonMask,
    size: u32,
) -> ProjectedTexture {
    use crate::render::raster::{NO_TRIANGLE, rasterize};
    let n_body = model.body_vertex_count;
    let body = &posed_vertices[..n_body];
    let raster = rasterize(camera, body, &model.triangles);
    let normals = crate::mesh::vertex_normals(body, &model.triangles);
    let eye = camera.eye();
    let bone_of_vertex: Vec<usize> = (0..n_body).map(|v| model.dominant_bone(v)).collect();
    let keeps_its_own_colour = |bone: usize| {
        let name = model.bones[bone].name.trim_start_matches("mixamorig:");
        name == "Head" || name == "Neck"
    };
    let photo_at = |xy: glam::Vec2| photo.sample(xy / glam::Vec2::new(photo.width as f32, photo.height as f32));
    // Pixels on the outline mix the person with the backdrop: sample only two pixels or more inside it.
    let background: Vec<bool> = mask.inside.iter().map(|&m| !m).collect();
    let depth_inside = crate::matte::distance_to(&background, mask.width, mask.height);
    let solid = |pixel: usize| depth_inside[pixel] >= 2.0;

    #[derive(Clone, Copy)]
    enum Texel {
        Empty,
        Seen,
        /// Unseen, of this bone, with the photo colour of the same part in front of it if there is one.
        Unseen(usize, Option<Vec3>),
    }
    let split = SeamSplit::of(model);
    let mut image = LinearImage::new(size, size, Vec3::ZERO);
    let mut state = vec![Texel::Empty; (size * size) as usize];
    let mut bone_sum = vec![(Vec3::ZERO, 0u32); model.bones.len()];
    for tri in &split.triangles {
        let corners = tri.map(|i| split.source_vertex[i as usize] as usize);
        let uv = tri.map(|i| model.uvs[split.source_uv[i as usize] as usize] * size as f32);
        for_each_covered_pixel(uv, size, size, |x, y, w| {
            let p = w[0] * body[corners[0]] + w[1] * body[corners[1]] + w[2] * body[corners[2]];
            let n = (w[0] * normals[corners[0]] + w[1] * normals[corners[1]] + w[2] * normals[corners[2]])
                .normalize_or_zero();
            let k = (0..3).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap();
            let bone = bone_of_vertex[corners[k]];
            let (xy, z) = camera.project(p);
            let (px, py) = (xy.x.floor() as i64, xy.y.floor() as i64);
            let in_image = z > 0.0 && px >= 0 && py >= 0 && px < camera.width as i64 && py < camera.height as i64;
            let i = (y * size + x) as usize;
            if !in_image {
                state[i] = Texel::Unseen(bone, None);
                return;
            }
            let pixel = (py as u32 * camera.width + px as u32) as usize;
            // Grazing views smear texels: only surfaces turned towards the camera by more than ~17 degrees count.
            let front_facing = n.dot((eye - p).normalize()) > 0.3;
            let visible = raster.triangle[pixel] != NO_TRIANGLE && z <= raster.depth[pixel] + 0.01;
            if visible && front_facing && solid(pixel) {
                let c = photo_at(xy);
                image.set(x, y, c);
                state[i] = Texel::Seen;
                bone_sum[bone].0 += c;
                bone_sum[bone].1 += 1;
                return;
            }
            // What is in front of this texel, if it is the same part and not a face.
            let front = raster.triangle[pixel];
            let same_part = front != NO_TRIANGLE
                && solid(pixel)
                && !keeps_its_own_colour(bone)
                && model.triangles[front as usize].iter().any(|&v| bone_of_vertex[v as usize] == bone);
            state[i] = Texel::Unseen(bone, same_part.then(|| photo_at(xy)));
        });
    }
    // Parts never seen borrow from their parent, up the skeleton.
    let mean_of = |mut bone: usize| loop {
        let (sum, count) = bone_sum[bone];
        if count > 0 {
            break sum / count as f32;
        }
        match model.bones[bone].parent {
            Some(p) => bone = p,
            None => break Vec3::splat(0.5),
        }
    };
    let (mut seen, mut total) = (0usize, 0usize);
    let mut filled = vec![false; state.len()];
    for (i, s) in state.iter().enumerate() {
        match *s {
            Texel::Empty => continue,
            Texel::Seen => seen += 1,
            Texel::Unseen(_, Some(c)) => image.pixels[i] = c,
            Texel::Unseen(bone, None) => image.pixels[i] = mean_of(bone),
        }
        total += 1;
        filled[i] = true;
    }
    dilate_into_gutters(&mut image, &mut filled, 8);
    ProjectedTexture { albedo: image, seen_fraction: seen as f32 / total.max(1) as f32 }
}
