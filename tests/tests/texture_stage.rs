//! TeCH's texture stage on a simulated guest whose true albedo is known: de-lighting with the booth's light (or
//! one estimated from the photo) brings the baked colours close to the true albedo where the photo sees the
//! guest, and much closer than the photo's lit colours; the unseen back takes the garments' colours, not a smear.

use glam::Vec3;
use lifelike_core::body::BodyModel;
use lifelike_core::frame::FrameSource;
use lifelike_core::guidance::NoGuidance;
use lifelike_core::image::LinearImage;
use lifelike_core::matte::PersonMask;
use lifelike_core::render::raster::NO_TRIANGLE;
use lifelike_core::texture::stage::occlusion_mask;
use lifelike_core::texture::{Lighting, Pattern, TextureInput, TextureProfile, TexturedSurface, reconstruct_texture};
use lifelike_sim::{BoothConfig, CameraModel, SimulatedBooth, Wardrobe};

/// A simulated guest photographed at 640x360 with the booth's webcam, with what the texture stage needs of its true
/// surface (which stands in for the geometry stage's: its posed and A-pose spaces are the same here).
struct Photographed {
    booth: SimulatedBooth,
    photo: LinearImage,
    mask: PersonMask,
    /// Per vertex of the true surface: the bone that moves it most and how much of it is face.
    part: Vec<usize>,
    face: Vec<f32>,
}

impl Photographed {
    fn new(body: &BodyModel, seed: u64, wardrobe: Wardrobe) -> Photographed {
        let mut config = BoothConfig::new(seed, CameraModel::Webcam720p);
        config.resolution = Some((640, 360));
        config.texture_size = 256;
        config.wardrobe = Some(wardrobe);
        let mut booth = SimulatedBooth::new(body, config);
        let photo = LinearImage::from_srgb8(&booth.grab().unwrap().rgb);
        let truth = booth.ground_truth();
        let (camera, mesh) = (truth.camera, truth.mesh);
        let mask = PersonMask { width: camera.width, height: camera.height, inside: truth.mask.to_vec() };
        let part = mesh
            .joints
            .iter()
            .zip(&mesh.weights)
            .map(|(j, w)| j[(0..4).max_by(|&a, &b| w[a].total_cmp(&w[b])).unwrap()] as usize)
            .collect();
        let face_of_body = lifelike_core::geometry::prior::face_weights(body);
        let face = mesh.source_vertex.iter().map(|&v| face_of_body.get(v as usize).copied().unwrap_or(0.0)).collect();
        Photographed { booth, photo, mask, part, face }
    }

    fn texture(&self, body: &BodyModel, lighting: Lighting, profile: &TextureProfile) -> TexturedSurface {
        let truth = self.booth.ground_truth();
        let input = TextureInput {
            body,
            posed: &truth.mesh.positions,
            bind: &truth.mesh.positions,
            triangles: &truth.mesh.triangles,
            part: &self.part,
            face: &self.face,
            face_normals: None,
            camera: *truth.camera,
            photo: &self.photo,
            mask: &self.mask,
            lighting,
            size: 512,
            progress: None,
        };
        reconstruct_texture(&input, profile, &mut NoGuidance, 1).unwrap()
    }
}

#[test]
fn de_lighting_recovers_the_true_albedo_where_the_photo_sees_the_guest() {
    let body = BodyModel::load_default().unwrap();
    let guest = Photographed::new(&body, 7, Wardrobe::Skirt);
    let (booth, mask) = (&guest.booth, &guest.mask);
    let truth = booth.ground_truth();
    let camera = *truth.camera;
    let mesh = truth.mesh;
    let run_with = |light, profile: &TextureProfile| guest.texture(&body, light, profile);
    let run = |light| run_with(light, &TextureProfile::ci());
    let lit = run(Lighting::AsIs);
    let delit = run(Lighting::Known(booth.light()));
    let estimated = run(Lighting::Estimated);
    assert!(delit.report.seen_fraction > 0.2 && delit.report.seen_fraction < 0.7, "{:?}", delit.report);

    // Compare where L_recon pulls: the baked colour at each trusted pixel's surface point against the truth there.
    let raster = lifelike_core::render::rasterize(&camera, &mesh.positions, &mesh.triangles);
    let m_occ = occlusion_mask(&camera, &mesh.positions, &mesh.triangles, mask);
    let error = |textured: &lifelike_core::texture::TexturedSurface| {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for i in 0..raster.triangle.len() {
            let t = raster.triangle[i];
            if t == NO_TRIANGLE || !m_occ[i] {
                continue;
            }
            let b = raster.barycentric[i];
            let tri = mesh.triangles[t as usize];
            let true_uv: glam::Vec2 = (0..3).map(|k| b[k] * mesh.uvs[tri[k] as usize]).sum();
            let our_uv: glam::Vec2 = (0..3).map(|k| b[k] * textured.atlas.corner_uv[t as usize][k]).sum();
            let d: Vec3 = textured.albedo.sample(our_uv) - truth.albedo.sample(true_uv);
            sum += d.abs().element_sum() as f64 / 3.0;
            n += 1;
        }
        (sum / n as f64) as f32
    };
    let (e_lit, e_delit, e_estimated) = (error(&lit), error(&delit), error(&estimated));
    let (truth_light, found) = (booth.light(), estimated.report.light.expect("a light is estimated"));
    println!(
        "mean absolute albedo error over {} trusted pixels: photo as it is {e_lit:.4}, de-lit with the booth's light \
         {e_delit:.4}, with the light estimated from the photo {e_estimated:.4} ({:.0} degrees off, ambient share {:.2} \
         against {:.2})",
        delit.report.recon_pixels,
        found.direction.dot(truth_light.direction).clamp(-1.0, 1.0).acos().to_degrees(),
        found.ambient / (found.ambient + found.diffuse),
        truth_light.ambient / (truth_light.ambient + truth_light.diffuse)
    );
    assert!(e_delit < 0.6 * e_lit, "de-lighting does not help: {e_delit} vs {e_lit}");
    assert!(e_delit < 0.035, "de-lit albedo error {e_delit}");
    assert!(e_estimated < 0.8 * e_lit, "the estimated light does not help: {e_estimated} vs {e_lit}");

    // The back: rendered from behind, the skirt and the top keep distinct colours (no one-colour smear), close
    // to the truth's mean on each.
    let behind = lifelike_core::camera::Camera::look_at(
        Vec3::new(0.0, 0.9, -3.0),
        Vec3::new(0.0, 0.9, 0.0),
        Vec3::Y,
        256,
        256,
        40.0,
    );
    let raster = lifelike_core::render::rasterize(&behind, &mesh.positions, &mesh.triangles);
    let (mut ours, mut theirs) = (Vec::new(), Vec::new());
    for i in 0..raster.triangle.len() {
        let t = raster.triangle[i];
        if t == NO_TRIANGLE {
            continue;
        }
        let b = raster.barycentric[i];
        let tri = mesh.triangles[t as usize];
        let true_uv: glam::Vec2 = (0..3).map(|k| b[k] * mesh.uvs[tri[k] as usize]).sum();
        let our_uv: glam::Vec2 = (0..3).map(|k| b[k] * delit.atlas.corner_uv[t as usize][k]).sum();
        ours.push(delit.albedo.sample(our_uv));
        theirs.push(truth.albedo.sample(true_uv));
    }
    let mae =
        ours.iter().zip(&theirs).map(|(a, b)| (*a - *b).abs().element_sum() / 3.0).sum::<f32>() / ours.len() as f32;
    let mean_truth = theirs.iter().sum::<Vec3>() / theirs.len() as f32;
    let smear = theirs.iter().map(|t| (*t - mean_truth).abs().element_sum() / 3.0).sum::<f32>() / theirs.len() as f32;
    println!("back view: mean absolute error {mae:.4}; painting it all the truth's mean colour would give {smear:.4}");
    assert!(mae < 0.8 * smear, "the back is no better than one colour smeared over it: {mae} vs {smear}");

    // Ψ_c is a residual over the direct bake (the de-lit photo where seen, the continuation elsewhere): with every
    // loss weighted zero it leaves that bake exactly as it is; with its losses it moves it only where they say
    // (L_CD, late), where an absolute Ψ_c at the same steps drifts small parts towards the colours most pixels have.
    let light = Lighting::Known(booth.light());
    let direct = run_with(light, &TextureProfile::named("direct").unwrap());
    let still = run_with(
        light,
        &TextureProfile { lambda_recon: 0.0, lambda_continue: 0.0, lambda_cd: 0.0, ..TextureProfile::ci() },
    );
    let mut absolute = TextureProfile { residual: false, ..TextureProfile::ci() };
    absolute.field.mlp.output = lifelike_core::field::mlp::Activation::Sigmoid;
    let absolute = run_with(light, &absolute);
    let texels = direct.atlas.texels();
    let gap = |a: &lifelike_core::texture::TexturedSurface| {
        let d: Vec<f32> = texels
            .iter()
            .map(|&(t, _, _)| (a.albedo.pixels[t as usize] - direct.albedo.pixels[t as usize]).abs().max_element())
            .collect();
        (d.iter().sum::<f32>() / d.len() as f32, d.iter().copied().fold(0.0f32, f32::max))
    };
    let ((_, still_max), (residual_mean, _), (absolute_mean, _)) = (gap(&still), gap(&delit), gap(&absolute));
    println!(
        "from the direct bake: residual Ψ_c with no loss at most {still_max:.2e}; with its losses {residual_mean:.4} \
         on average, an absolute Ψ_c {absolute_mean:.4}"
    );
    assert!(still_max < 1e-5, "a residual Ψ_c with nothing to pull it changed the bake by {still_max}");
    assert!(
        residual_mean < 0.5 * absolute_mean,
        "the residual Ψ_c drifts from the bake as much as an absolute one: {residual_mean} vs {absolute_mean}"
    );
}

#[test]
fn a_parts_garment_colours_keep_checks_and_stripes_and_fold_a_print_or_shading_into_the_garment() {
    use lifelike_core::texture::stage::garment_palette;
    let grey = Vec3::new(0.20, 0.20, 0.21);
    let teal = Vec3::new(0.01, 0.20, 0.20);
    let mut rng = lifelike_core::rng::SplitMix64::new(3);
    // Shading left after de-lighting: up to ±15% in brightness.
    let mut shaded = |c: Vec3| c * (1.0 + 0.3 * (rng.next_f32() - 0.5));
    let close = |palette: &[Vec3], c: Vec3| palette.iter().any(|p| (*p - c).abs().max_element() < 0.02);
    let solid: Vec<Vec3> = (0..2000).map(|_| shaded(grey)).collect();
    let palette = garment_palette(&solid);
    assert!(palette.len() == 1 && close(&palette, grey), "a shaded solid shirt: {palette:?}");
    let print: Vec<Vec3> = (0..2000).map(|i| if i % 12 == 0 { teal } else { shaded(grey) }).collect();
    let palette = garment_palette(&print);
    assert!(palette.len() == 1 && close(&palette, grey), "a shirt with an 8% chest print: {palette:?}");
    let checks: Vec<Vec3> = (0..2000).map(|i| shaded(if i % 2 == 0 { teal } else { grey })).collect();
    let palette = garment_palette(&checks);
    assert!(palette.len() == 2 && close(&palette, grey) && close(&palette, teal), "checks: {palette:?}");
    // Red and green stripes with a 5% skin collar and a 5% dark armpit (sim-209's chest): the stripes' two colours,
    // not their blend (a brown no pixel has, which then painted the back), the collar and the shadow folded in.
    let (red, green) = (Vec3::new(0.40, 0.025, 0.024), Vec3::new(0.10, 0.12, 0.03));
    let (skin, dark) = (Vec3::new(0.80, 0.62, 0.52), Vec3::splat(0.005));
    let stripes: Vec<Vec3> = (0..2000)
        .map(|i| match i % 20 {
            0 => skin,
            1 => dark,
            _ => shaded(if (i / 20) % 2 == 0 { red } else { green }),
        })
        .collect();
    let palette = garment_palette(&stripes);
    assert!(palette.len() == 2 && close(&palette, red) && close(&palette, green), "stripes and a collar: {palette:?}");
    assert!(garment_palette(&[]).is_empty());
}

#[test]
fn long_hair_seen_beside_the_neck_falls_down_the_back_and_short_hair_leaves_the_back_to_the_shirt() {
    let body = BodyModel::load_default().unwrap();
    // (seed, wardrobe, whether the truth has hair below the chin at the back)
    for (seed, wardrobe, long) in [(8, Wardrobe::Hair, true), (9, Wardrobe::Hair, true), (8, Wardrobe::Fitted, false)] {
        let guest = Photographed::new(&body, seed, wardrobe);
        let truth = guest.booth.ground_truth();
        let mesh = truth.mesh;
        let face = &guest.face;
        let textured =
            guest.texture(&body, Lighting::Known(guest.booth.light()), &TextureProfile::named("direct").unwrap());
        // From behind, below the chin: the truth's hair pixels (its colour near the crown's) and the rest.
        let chin =
            (0..face.len()).filter(|&v| face[v] > 0.5).map(|v| mesh.positions[v].y).fold(f32::INFINITY, f32::min);
        let top = mesh.positions.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max);
        let behind = lifelike_core::camera::Camera::look_at(
            Vec3::new(0.0, top - 0.3, -1.5),
            Vec3::new(0.0, top - 0.3, 0.0),
            Vec3::Y,
            256,
            256,
            30.0,
        );
        let raster = lifelike_core::render::rasterize(&behind, &mesh.positions, &mesh.triangles);
        let colours = |i: usize| {
            let (t, b) = (raster.triangle[i], raster.barycentric[i]);
            let tri = mesh.triangles[t as usize];
            let point: Vec3 = (0..3).map(|k| b[k] * mesh.positions[tri[k] as usize]).sum();
            let true_uv: glam::Vec2 = (0..3).map(|k| b[k] * mesh.uvs[tri[k] as usize]).sum();
            let our_uv: glam::Vec2 = (0..3).map(|k| b[k] * textured.atlas.corner_uv[t as usize][k]).sum();
            (point, truth.albedo.sample(true_uv), textured.albedo.sample(our_uv))
        };
        let pixels: Vec<usize> = (0..raster.triangle.len()).filter(|&i| raster.triangle[i] != NO_TRIANGLE).collect();
        let crown: Vec<(Vec3, Vec3)> =
            pixels.iter().map(|&i| colours(i)).filter(|(p, _, _)| p.y > top - 0.05).map(|(_, t, o)| (t, o)).collect();
        let mean = |c: &[Vec3]| c.iter().sum::<Vec3>() / c.len() as f32;
        let (true_hair, our_hair) = (
            mean(&crown.iter().map(|c| c.0).collect::<Vec<_>>()),
            mean(&crown.iter().map(|c| c.1).collect::<Vec<_>>()),
        );
        let below: Vec<(Vec3, Vec3, Vec3)> =
            pixels.iter().map(|&i| colours(i)).filter(|(p, _, _)| p.y < chin - 0.02).collect();
        // In √RGB, where dark colours (hair, a dark shirt) are as far apart as they look.
        let sqrt = |c: Vec3| Vec3::new(c.x.max(0.0).sqrt(), c.y.max(0.0).sqrt(), c.z.max(0.0).sqrt());
        let is_hair = |c: Vec3, hair: Vec3| (sqrt(c) - sqrt(hair)).abs().max_element() < 0.07;
        let (hair_px, rest_px): (Vec<_>, Vec<_>) = below.iter().partition(|(_, t, _)| is_hair(*t, true_hair));
        let share = |px: &[&(Vec3, Vec3, Vec3)]| {
            px.iter().filter(|(_, _, o)| is_hair(*o, our_hair)).count() as f32 / px.len().max(1) as f32
        };
        let (on_hair, on_rest) = (share(&hair_px), share(&rest_px));
        println!(
            "seed {seed} {}: behind, below the chin, {} truth hair pixels of which {:.0}% hair-coloured in ours, \
             {} other pixels of which {:.0}%",
            wardrobe.name(),
            hair_px.len(),
            100.0 * on_hair,
            rest_px.len(),
            100.0 * on_rest
        );
        // Measured: 72% and 38% of the hair down the back (the photo cannot say how far it falls, nor how wide it
        // spreads behind the shoulders), 0-8% of the rest (the hair's border); without the rule none of either.
        if long {
            assert!(hair_px.len() > 300, "seed {seed}: the truth's hair below the chin: {} px", hair_px.len());
            assert!(on_hair > 0.33, "seed {seed}: {:.0}% of the hair down the back is hair-coloured", 100.0 * on_hair);
        }
        assert!(on_rest < 0.1, "seed {seed}: {:.0}% of the shirt's back is hair-coloured", 100.0 * on_rest);
    }
}

#[test]
fn stripes_and_checks_carry_round_to_the_back_at_their_own_height() {
    // The unseen back continues the photo's front at the back texel's own height and side: the camera's ray
    // through a back texel meets the front 2-3 cm higher or lower (the body's depth times the ray's slope), half
    // a stripe of these shirts. Behind the torso, each truth pixel of the top is one of its two colours; ours
    // should be the same one.
    let body = BodyModel::load_default().unwrap();
    for seed in [6, 24, 35, 19] {
        let guest = Photographed::new(&body, seed, Wardrobe::Fitted);
        let outfit = &guest.booth.subject().expect("a sampled guest").outfit;
        assert!(
            matches!(outfit.pattern, Pattern::Stripes(_) | Pattern::Checks(_)),
            "seed {seed}: {:?}",
            outfit.pattern
        );
        let truth = guest.booth.ground_truth();
        let mesh = truth.mesh;
        let textured =
            guest.texture(&body, Lighting::Known(guest.booth.light()), &TextureProfile::named("direct").unwrap());
        let chest = body.keypoints(&truth.subject.unwrap().posed_vertices)[5].y - 0.1;
        let behind = lifelike_core::camera::Camera::look_at(
            Vec3::new(0.0, chest, -1.5),
            Vec3::new(0.0, chest, 0.0),
            Vec3::Y,
            256,
            256,
            30.0,
        );
        let raster = lifelike_core::render::rasterize(&behind, &mesh.positions, &mesh.triangles);
        let sqrt = |c: Vec3| Vec3::new(c.x.max(0.0).sqrt(), c.y.max(0.0).sqrt(), c.z.max(0.0).sqrt());
        let which = |c: Vec3| {
            let d = outfit.top.map(|t| (sqrt(c) - sqrt(t)).length());
            (usize::from(d[1] < d[0]), d[0].min(d[1]))
        };
        let (mut agree, mut total) = (0usize, 0usize);
        for i in 0..raster.triangle.len() {
            let t = raster.triangle[i];
            if t == NO_TRIANGLE {
                continue;
            }
            let (b, tri) = (raster.barycentric[i], mesh.triangles[t as usize]);
            let true_uv: glam::Vec2 = (0..3).map(|k| b[k] * mesh.uvs[tri[k] as usize]).sum();
            let (stripe, off) = which(truth.albedo.sample(true_uv));
            // The top's own pixels only (not the arms' skin, the trousers or a border's blend).
            if off > 0.05 {
                continue;
            }
            let our_uv: glam::Vec2 = (0..3).map(|k| b[k] * textured.atlas.corner_uv[t as usize][k]).sum();
            agree += usize::from(which(textured.albedo.sample(our_uv)).0 == stripe);
            total += 1;
        }
        let share = agree as f32 / total.max(1) as f32;
        println!(
            "seed {seed} {:?}: behind, {total} pixels of the top, {:.0}% the truth's colour",
            outfit.pattern,
            100.0 * share
        );
        assert!(total > 2000, "seed {seed}: {total} pixels of the top behind");
        // Measured: stripes 89-90% (78-83% where the camera's ray met the front), checks 79% (68%); what is left
        // is the borders (a stripe's edge moves with the fold of the cloth) and the back behind the arms.
        let least = if matches!(outfit.pattern, Pattern::Stripes(_)) { 0.86 } else { 0.74 };
        assert!(share > least, "seed {seed}: {:.0}% of the top's back the truth's colour", 100.0 * share);
    }
}
