//! A small deterministic software rasteriser: primitives (boxes, cylinders, ellipsoids as
//! coarse meshes) through a calibrated pinhole camera with Brown–Conrady distortion, z-buffered,
//! flat Lambert shading, RGB8 output at the camera's resolution.
//!
//! Determinism: all arithmetic is f32 in a fixed order (primitives in slice order, triangles in
//! mesh order, pixels row-major), a pixel is replaced only by a strictly nearer fragment, so the
//! same primitives give the same bytes on every run. Pixel (0, 0) is the centre of the top-left
//! pixel, as in `crate::camera`. Distortion is applied to vertices (straight edges stay straight
//! inside a triangle), which is exact for the D435's zero distortion and a close approximation
//! for mild lenses; the distortion itself is `camera::brown_conrady` in f32.

use super::shape::{Mesh, MeshKind, Shape};
use crate::camera::{Camera, brown_conrady};
use crate::image::RgbImage;
use nalgebra::{Isometry3, Vector3};

/// One thing to draw: a shape at a base-frame pose, in one colour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    pub shape: Shape,
    pub pose: Isometry3<f64>,
    pub colour: [u8; 3],
}

/// Lighting and colour grading of a frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RenderStyle {
    /// Direction towards the light, base frame (normalised when used). Default: above, in
    /// front of and to the right of the robot, `[0.4, -0.3, 1.0]`.
    pub light_direction: [f64; 3],
    /// Ambient fraction of the surface colour, default 0.45.
    pub ambient: f64,
    /// Diffuse (Lambert) fraction, default 0.6.
    pub diffuse: f64,
    /// Colour of pixels no surface covers (the far wall), default `[70, 74, 82]`.
    pub background: [u8; 3],
    /// Per-channel gain applied to every shaded colour, default `[1, 1, 1]`.
    pub colour_gain: [f64; 3],
    /// Per-channel offset (0–255 units) added after the gain, default `[0, 0, 0]`.
    pub colour_bias: [f64; 3],
}

impl Default for RenderStyle {
    fn default() -> Self {
        Self {
            light_direction: [0.4, -0.3, 1.0],
            ambient: 0.45,
            diffuse: 0.6,
            background: [70, 74, 82],
            colour_gain: [1.0, 1.0, 1.0],
            colour_bias: [0.0, 0.0, 0.0],
        }
    }
}

/// Near clipping plane, metres in front of the camera.
const NEAR_M: f32 = 0.02;

/// The rasteriser and its reusable buffers.
#[derive(Clone, Debug)]
pub struct Renderer {
    box_mesh: Mesh,
    cylinder_mesh: Mesh,
    sphere_mesh: Mesh,
    /// 1/z of the nearest fragment per pixel (0 = nothing drawn).
    inverse_depth: Vec<f32>,
    camera_vertices: Vec<[f32; 3]>,
}

impl Default for Renderer {
    fn default() -> Self {
        Self::new()
    }
}

/// Camera parameters in f32 for the inner loops.
#[derive(Clone, Copy)]
struct Projection {
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    distortion: [f32; 5],
    distorted: bool,
}

impl Projection {
    /// Pixel of a camera-frame point with z > 0: normalised coordinates, Brown–Conrady
    /// distortion (OpenCV's model), then intrinsics.
    #[inline]
    fn project(&self, p: [f32; 3]) -> [f32; 3] {
        let inverse_z = 1.0 / p[2];
        let mut x = p[0] * inverse_z;
        let mut y = p[1] * inverse_z;
        if self.distorted {
            [x, y] = brown_conrady(self.distortion, [x, y]);
        }
        [self.fx * x + self.cx, self.fy * y + self.cy, inverse_z]
    }
}

impl Renderer {
    pub fn new() -> Self {
        Self {
            box_mesh: Mesh::unit_box(),
            cylinder_mesh: Mesh::unit_cylinder(12),
            sphere_mesh: Mesh::unit_sphere(6, 10),
            inverse_depth: Vec::new(),
            camera_vertices: Vec::new(),
        }
    }

    /// Draws `primitives` through `camera` at the camera's resolution.
    pub fn render(
        &mut self,
        camera: &Camera,
        primitives: &[Primitive],
        style: &RenderStyle,
    ) -> RgbImage {
        let width = camera.width as usize;
        let height = camera.height as usize;
        let mut image = RgbImage::filled(camera.width, camera.height, style.background);
        self.inverse_depth.clear();
        self.inverse_depth.resize(width * height, 0.0);
        let projection = Projection {
            fx: camera.fx as f32,
            fy: camera.fy as f32,
            cx: camera.cx as f32,
            cy: camera.cy as f32,
            distortion: camera.distortion.map(|k| k as f32),
            distorted: camera.distortion.iter().any(|&k| k != 0.0),
        };
        let camera_t_base = camera.base_T_camera.inverse();
        let light = camera_t_base.rotation * Vector3::from(style.light_direction);
        let light = light.try_normalize(1e-12).unwrap_or_else(Vector3::z);
        let light = [light.x as f32, light.y as f32, light.z as f32];
        let shading = Shading {
            ambient: style.ambient as f32,
            diffuse: style.diffuse as f32,
            gain: style.colour_gain.map(|g| g as f32),
            bias: style.colour_bias.map(|b| b as f32),
            light,
        };
        for primitive in primitives {
            let (kind, scale, centre) = primitive.shape.mesh_scale_centre();
            let camera_t_shape = camera_t_base
                * primitive.pose
                * Isometry3::translation(centre[0], centre[1], centre[2]);
            let rotation = camera_t_shape.rotation.to_rotation_matrix();
            let r = rotation.matrix();
            let t = camera_t_shape.translation.vector;
            // Affine map of unit-mesh vertices: p_cam = R·diag(scale)·v + t.
            let mut m = [[0.0f32; 4]; 3];
            for row in 0..3 {
                for col in 0..3 {
                    m[row][col] = (r[(row, col)] * scale[col]) as f32;
                }
                m[row][3] = t[row] as f32;
            }
            let mesh = match kind {
                MeshKind::Box => &self.box_mesh,
                MeshKind::Cylinder => &self.cylinder_mesh,
                MeshKind::Sphere => &self.sphere_mesh,
            };
            self.camera_vertices.clear();
            for v in &mesh.vertices {
                self.camera_vertices.push([
                    m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2] + m[0][3],
                    m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2] + m[1][3],
                    m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2] + m[2][3],
                ]);
            }
            let shape_centre = [m[0][3], m[1][3], m[2][3]];
            for triangle in &mesh.triangles {
                let a = self.camera_vertices[triangle[0] as usize];
                let b = self.camera_vertices[triangle[1] as usize];
                let c = self.camera_vertices[triangle[2] as usize];
                draw_triangle(
                    &mut image.data,
                    &mut self.inverse_depth,
                    width,
                    height,
                    &projection,
                    &shading,
                    primitive.colour,
                    [a, b, c],
                    shape_centre,
                );
            }
        }
        image
    }
}

struct Shading {
    ambient: f32,
    diffuse: f32,
    gain: [f32; 3],
    bias: [f32; 3],
    light: [f32; 3],
}

#[inline]
fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Shades, culls, clips and rasterises one camera-frame triangle of a convex shape.
#[allow(clippy::too_many_arguments)]
fn draw_triangle(
    pixels: &mut [u8],
    inverse_depth: &mut [f32],
    width: usize,
    height: usize,
    projection: &Projection,
    shading: &Shading,
    colour: [u8; 3],
    vertices: [[f32; 3]; 3],
    shape_centre: [f32; 3],
) {
    let [a, b, c] = vertices;
    if a[2] < NEAR_M && b[2] < NEAR_M && c[2] < NEAR_M {
        return;
    }
    let mut normal = cross(sub(b, a), sub(c, a));
    let centroid = [
        (a[0] + b[0] + c[0]) / 3.0,
        (a[1] + b[1] + c[1]) / 3.0,
        (a[2] + b[2] + c[2]) / 3.0,
    ];
    // Convex shapes: the outward normal points away from the shape's centre.
    if dot(normal, sub(centroid, shape_centre)) < 0.0 {
        normal = [-normal[0], -normal[1], -normal[2]];
    }
    // Back face: the camera (at the origin) is behind the surface.
    if dot(normal, centroid) >= 0.0 {
        return;
    }
    let length = dot(normal, normal).sqrt();
    if length <= 0.0 {
        return;
    }
    // Lambert: I = ambient + diffuse·max(0, n̂·l̂).
    let lambert = (dot(normal, shading.light) / length).max(0.0);
    let intensity = shading.ambient + shading.diffuse * lambert;
    let mut rgb = [0u8; 3];
    for k in 0..3 {
        let value = colour[k] as f32 * intensity * shading.gain[k] + shading.bias[k];
        rgb[k] = value.clamp(0.0, 255.0).round() as u8;
    }
    // Clip against the near plane (Sutherland–Hodgman, one plane): at most a quad.
    let mut polygon = [[0.0f32; 3]; 4];
    let mut count = 0;
    for i in 0..3 {
        let current = vertices[i];
        let next = vertices[(i + 1) % 3];
        let current_in = current[2] >= NEAR_M;
        let next_in = next[2] >= NEAR_M;
        if current_in {
            polygon[count] = current;
            count += 1;
        }
        if current_in != next_in {
            let t = (NEAR_M - current[2]) / (next[2] - current[2]);
            polygon[count] = [
                current[0] + t * (next[0] - current[0]),
                current[1] + t * (next[1] - current[1]),
                NEAR_M,
            ];
            count += 1;
        }
    }
    let screen = [
        projection.project(polygon[0]),
        projection.project(polygon[1]),
        projection.project(polygon[2]),
        projection.project(polygon[3]),
    ];
    for fan in 1..count.saturating_sub(1) {
        rasterise(
            pixels,
            inverse_depth,
            width,
            height,
            [screen[0], screen[fan], screen[fan + 1]],
            rgb,
        );
    }
}

/// Fills the pixels whose centres lie inside the screen triangle (u, v, 1/z), keeping the
/// nearest fragment. 1/z is affine in screen space, so its barycentric interpolation is exact.
fn rasterise(
    pixels: &mut [u8],
    inverse_depth: &mut [f32],
    width: usize,
    height: usize,
    triangle: [[f32; 3]; 3],
    rgb: [u8; 3],
) {
    let [p0, p1, p2] = triangle;
    let area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]);
    if area.abs() < 1e-12 {
        return;
    }
    let min_x = p0[0].min(p1[0]).min(p2[0]).ceil().max(0.0);
    let max_x = p0[0].max(p1[0]).max(p2[0]).floor().min(width as f32 - 1.0);
    let min_y = p0[1].min(p1[1]).min(p2[1]).ceil().max(0.0);
    let max_y = p0[1].max(p1[1]).max(p2[1]).floor().min(height as f32 - 1.0);
    if min_x > max_x || min_y > max_y {
        return;
    }
    let inverse_area = 1.0 / area;
    // Edge function of edge (i → j) at point p: (pj − pi) × (p − pi); weight of the opposite
    // vertex. Normalised by the signed area so inside means all three ≥ 0 for either winding.
    let edge = |pi: [f32; 3], pj: [f32; 3]| {
        let a = (pi[1] - pj[1]) * inverse_area;
        let b = (pj[0] - pi[0]) * inverse_area;
        let c = (pi[0] * pj[1] - pi[1] * pj[0]) * inverse_area;
        (a, b, c)
    };
    let (a0, b0, c0) = edge(p1, p2);
    let (a1, b1, c1) = edge(p2, p0);
    let (a2, b2, c2) = edge(p0, p1);
    let (x_start, x_end) = (min_x as usize, max_x as usize);
    for y in min_y as usize..=max_y as usize {
        let yf = y as f32;
        let row = y * width;
        let mut w0 = a0 * min_x + b0 * yf + c0;
        let mut w1 = a1 * min_x + b1 * yf + c1;
        let mut w2 = a2 * min_x + b2 * yf + c2;
        for x in x_start..=x_end {
            if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                let depth = w0 * p0[2] + w1 * p1[2] + w2 * p2[2];
                let index = row + x;
                if depth > inverse_depth[index] {
                    inverse_depth[index] = depth;
                    let offset = index * 3;
                    pixels[offset] = rgb[0];
                    pixels[offset + 1] = rgb[1];
                    pixels[offset + 2] = rgb[2];
                }
            }
            w0 += a0;
            w1 += a1;
            w2 += a2;
        }
    }
}

/// The same camera at another resolution: focal lengths and principal point scale with the
/// image, with pixel centres kept aligned (c' = (c + ½)·s − ½).
pub fn camera_at_resolution(camera: &Camera, width: u32, height: u32) -> Camera {
    let sx = width as f64 / camera.width as f64;
    let sy = height as f64 / camera.height as f64;
    Camera {
        width,
        height,
        fx: camera.fx * sx,
        fy: camera.fy * sy,
        cx: (camera.cx + 0.5) * sx - 0.5,
        cy: (camera.cy + 0.5) * sy - 0.5,
        distortion: camera.distortion,
        base_T_camera: camera.base_T_camera,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube_at(x: f64, half: f64, colour: [u8; 3]) -> Primitive {
        Primitive {
            shape: Shape::Box {
                half_extents_m: [half; 3],
                centre_m: [0.0; 3],
            },
            pose: Isometry3::translation(x, 0.0, 0.0),
            colour,
        }
    }

    /// A camera on the −x side of the origin looking along +x.
    fn camera(width: u32, height: u32) -> Camera {
        let pose = crate::camera::look_at(
            &nalgebra::Point3::new(-1.0, 0.0, 0.0),
            &nalgebra::Point3::origin(),
            &Vector3::z(),
        )
        .unwrap();
        Camera {
            width,
            height,
            fx: width as f64,
            fy: width as f64,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: [0.0; 5],
            base_T_camera: pose,
        }
    }

    #[test]
    fn a_cube_face_on_covers_its_projected_square_with_the_lambert_colour() {
        let mut renderer = Renderer::new();
        let style = RenderStyle {
            light_direction: [-1.0, 0.0, 0.0],
            ambient: 0.2,
            diffuse: 0.5,
            ..RenderStyle::default()
        };
        // Face at x = −0.1, 0.9 m from the camera, 0.2 m wide: f·0.2/0.9 = 14.2 px at f = 64.
        let image = renderer.render(&camera(64, 64), &[cube_at(0.0, 0.1, [200, 100, 0])], &style);
        // The face normal points at the light: I = 0.2 + 0.5 = 0.7 → (140, 70, 0).
        assert_eq!(image.get(32, 32), [140, 70, 0]);
        let covered = (0..64 * 64)
            .filter(|i| image.get(i % 64, i / 64) != style.background)
            .count();
        let side = 64.0 * 0.2 / 0.9;
        assert!(
            (covered as f64 - side * side).abs() < 4.0 * side,
            "{covered}"
        );
    }

    #[test]
    fn the_nearer_surface_wins_whatever_the_drawing_order() {
        let mut renderer = Renderer::new();
        let style = RenderStyle::default();
        let near = cube_at(-0.3, 0.05, [255, 0, 0]);
        let far = cube_at(0.3, 0.3, [0, 0, 255]);
        let a = renderer.render(&camera(32, 32), &[near, far], &style);
        let b = renderer.render(&camera(32, 32), &[far, near], &style);
        assert_eq!(a, b);
        let centre = a.get(16, 16);
        assert!(centre[0] > 0 && centre[2] == 0, "{centre:?}");
        let edge = a.get(16, 10);
        assert!(edge[2] > 0 && edge[0] == 0, "{edge:?}");
    }

    #[test]
    fn geometry_behind_the_camera_is_clipped_not_mirrored() {
        let mut renderer = Renderer::new();
        let style = RenderStyle::default();
        // A slab crossing the camera plane: only its front part may show.
        let slab = Primitive {
            shape: Shape::Box {
                half_extents_m: [2.0, 0.5, 0.5],
                centre_m: [0.0; 3],
            },
            pose: Isometry3::translation(-1.0, 0.0, -0.6),
            colour: [0, 255, 0],
        };
        let image = renderer.render(&camera(32, 32), &[slab], &style);
        // Top half of the image looks above the slab's top (z = −0.1) at every distance.
        for x in 0..32 {
            assert_eq!(image.get(x, 2), style.background);
        }
        assert_ne!(image.get(16, 31), style.background);
    }

    #[test]
    fn resized_camera_keeps_pixel_centres_aligned_and_normalized_coordinates_equal() {
        let mut big = camera(640, 480);
        big.distortion = [0.1, -0.05, 0.001, 0.002, 0.01];
        let small = camera_at_resolution(&big, 64, 48);
        let point = nalgebra::Point3::new(0.5, 0.1, -0.05);
        let pixel = |c: &Camera| c.project_pixel(&point).coordinates().unwrap();
        let (a, b) = (pixel(&big), pixel(&small));
        assert!(((a[0] + 0.5) / 10.0 - 0.5 - b[0]).abs() < 1e-9);
        assert!(((a[1] + 0.5) / 10.0 - 0.5 - b[1]).abs() < 1e-9);
        let normalized = |c: &Camera| c.project_normalized(&point).coordinates().unwrap();
        let (a, b) = (normalized(&big), normalized(&small));
        assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12);
    }
}
