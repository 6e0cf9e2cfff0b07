//! Evaluation metrics of the paper's protocol (issue 6, as in the ICON evaluator): surface distances (P2S, Chamfer),
//! normal-image error, PSNR, SSIM, FLIP (in place of LPIPS, which stays pluggable) and error heat maps.
//! Pure computation: the bench runner renders, reads and writes; everything here takes meshes and images.

pub mod flip;
pub mod images;
pub mod surface;

pub use flip::{DEFAULT_PIXELS_PER_DEGREE, FlipResult, flip};
pub use images::{
    EVAL_IMAGE_SIZE, ErrorHeatmap, LpipsModel, NoLpipsModel, PixelBox, VIEW_ANGLES_DEG, coverage_mask,
    load_lpips_model, mask_bounding_box, normal_error, normal_error_views, orbit_cameras, orbit_cameras_framing,
    orbit_cameras_orthographic, psnr, render_normal_views, render_normals, ssim, values_for_png,
};
pub use surface::{
    Closest, MIN_SAMPLES, Surface, SurfaceDistances, SurfaceIndex, chamfer, closest_point_on_triangle, mean_distance,
    p2s, point_triangle_distance, sample_points, surface_distances,
};
