//! Tests of the rasteriser against analytic pictures: areas, depth order, interpolation,
//! orientation of the view, the outline of a sphere and Lambert's cosine law.

use super::*;
use crate::stages::primitives;

const WHITE: [u8; 3] = [255, 255, 255];

/// Camera-facing light, no ambient term: a face turned to the viewer keeps its exact colour.
fn flat_view(width: u32, height: u32, margin: f64) -> View {
    View {
        width,
        height,
        margin,
        light: [0.0, 0.0, 1.0],
        ambient: 0.0,
        diffuse: 1.0,
        ..View::default()
    }
}

fn covered(image: &Image) -> usize {
    image.pixels().filter(|&p| p != WHITE).count()
}

fn mesh(vertices: Vec<[f64; 3]>, faces: Vec<[u32; 3]>) -> Mesh {
    Mesh::new(vertices, faces).unwrap()
}

#[test]
fn a_facing_triangle_covers_its_outline_and_nothing_else() {
    // Bounding box [0, 1]² → [20, 180]² (200 px, margin 0.1, y down): corners at pixel
    // coordinates (20, 180), (180, 180), (20, 20); the inside is x ≥ 20, y ≤ 180, x ≤ y.
    let m = mesh(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        vec![[0, 1, 2]],
    );
    let red = vec![[200, 0, 0]; 3];
    let im = render(&m, &red, &flat_view(200, 200, 0.1)).unwrap();
    let mut inside_missed = 0;
    let mut outside_hit = 0;
    for y in 0..200 {
        for x in 0..200 {
            let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
            // Signed distance to the outline, positive inside.
            let d = (px - 20.0).min(180.0 - py).min((py - px) / 2f64.sqrt());
            let hit = im.pixel(x, y) != WHITE;
            if d > 0.75 && !hit {
                inside_missed += 1;
            }
            if d < -0.75 && hit {
                outside_hit += 1;
            }
            if hit {
                assert_eq!(im.pixel(x, y), [200, 0, 0]);
            }
        }
    }
    assert_eq!((inside_missed, outside_hit), (0, 0));
    let area = 160.0 * 160.0 / 2.0;
    let perimeter = 160.0 * (2.0 + 2f64.sqrt());
    let n = covered(&im) as f64;
    assert!(
        (n - area).abs() <= 0.5 * perimeter,
        "{n} pixels for an area of {area}"
    );
}

#[test]
fn an_unreferenced_vertex_does_not_change_the_picture() {
    let tri = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let alone = render(
        &mesh(tri.clone(), vec![[0, 1, 2]]),
        &[[9, 99, 199]; 3],
        &View::default(),
    );
    let mut stray = tri;
    stray.push([50.0, -40.0, 3.0]);
    let with_stray = render(
        &mesh(stray, vec![[0, 1, 2]]),
        &[[9, 99, 199]; 4],
        &View::default(),
    );
    assert_eq!(alone.unwrap(), with_stray.unwrap());
}

#[test]
fn the_nearer_triangle_wins_whatever_the_draw_order() {
    // Two overlapping triangles: red at z = 0, blue at z = 0.5 (nearer: the camera is at +z).
    let vertices = vec![
        [0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.0, 2.0, 0.0],
        [0.5, 0.5, 0.5],
        [2.5, 0.5, 0.5],
        [0.5, 2.5, 0.5],
    ];
    let colours = [[255, 0, 0]; 3]
        .into_iter()
        .chain([[0, 0, 255]; 3])
        .collect::<Vec<_>>();
    let view = flat_view(100, 100, 0.0);
    for faces in [vec![[0, 1, 2], [3, 4, 5]], vec![[3, 4, 5], [0, 1, 2]]] {
        let im = render(&mesh(vertices.clone(), faces.clone()), &colours, &view).unwrap();
        // Bounding box [0, 2.5]² → 40 px a unit. (1, 1) is in both; (0.2, 0.2) only in red.
        let at = |x: f64, y: f64| im.pixel((40.0 * x) as u32, (100.0 - 40.0 * y) as u32);
        assert_eq!(at(1.0, 1.0), [0, 0, 255], "faces {faces:?}");
        assert_eq!(at(0.2, 0.2), [255, 0, 0], "faces {faces:?}");
        assert_eq!(at(2.2, 2.2), WHITE);
    }
}

#[test]
fn vertex_colours_are_interpolated() {
    let m = mesh(
        vec![[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0]],
        vec![[0, 1, 2]],
    );
    let colours = [[255, 0, 0], [0, 255, 0], [0, 0, 255]];
    let im = render(&m, &colours, &flat_view(300, 300, 0.0)).unwrap();
    // Centroid (1, 1) → pixel (100, 200); its centre is (100.5, 199.5), a hair off the centroid.
    let c = im.pixel(100, 199);
    for (k, &v) in c.iter().enumerate() {
        assert!((v as i32 - 85).abs() <= 2, "channel {k} of {c:?}");
    }
    // Near each corner, that corner's colour dominates.
    let near_a = im.pixel(1, 298);
    assert!(
        near_a[0] > 240 && near_a[1] < 10 && near_a[2] < 10,
        "{near_a:?}"
    );
    let near_b = im.pixel(296, 298);
    assert!(
        near_b[1] > 240 && near_b[0] < 10 && near_b[2] < 10,
        "{near_b:?}"
    );
}

#[test]
fn turning_the_camera_half_way_round_shows_the_back() {
    // A red square at z = +1 and a blue one at z = −1, and a green marker in front on the +x side.
    let square = |z: f64| {
        [
            [-1.0, -1.0, z],
            [1.0, -1.0, z],
            [1.0, 1.0, z],
            [-1.0, 1.0, z],
        ]
    };
    let mut vertices: Vec<[f64; 3]> = square(1.0).into_iter().chain(square(-1.0)).collect();
    vertices.extend([[0.5, -0.2, 1.1], [0.9, -0.2, 1.1], [0.7, 0.2, 1.1]]);
    let faces = vec![[0, 1, 2], [0, 2, 3], [4, 6, 5], [4, 7, 6], [8, 9, 10]];
    let colours: Vec<[u8; 3]> = [[255, 0, 0]; 4]
        .into_iter()
        .chain([[0, 0, 255]; 4])
        .chain([[0, 255, 0]; 3])
        .collect();
    let m = mesh(vertices, faces);
    let front = render(&m, &colours, &flat_view(100, 100, 0.0)).unwrap();
    assert_eq!(front.pixel(50, 30), [255, 0, 0]);
    let green = |im: &Image| -> Vec<u32> {
        (0..im.width())
            .filter(|&x| im.pixel(x, 50) == [0, 255, 0])
            .collect()
    };
    let g = green(&front);
    assert!(
        !g.is_empty() && g.iter().all(|&x| x > 50),
        "marker on the right: {g:?}"
    );
    let mut back_view = flat_view(100, 100, 0.0);
    back_view.azimuth_deg = 180.0;
    let back = render(&m, &colours, &back_view).unwrap();
    assert_eq!(back.pixel(50, 30), [0, 0, 255]);
    assert!(
        green(&back).is_empty(),
        "the marker is behind the red square now"
    );
    // From the +x side (azimuth 90°) all three lie in planes through the view direction:
    // edge-on, they cover (almost) nothing.
    let mut side = flat_view(100, 100, 0.0);
    side.azimuth_deg = 90.0;
    let side_image = render(&m, &colours, &side).unwrap();
    assert!(covered(&side_image) < covered(&front) / 10);
}

#[test]
fn azimuth_and_elevation_turn_the_camera_the_documented_way() {
    // A triangle in the plane x = 1 is seen face-on from +x (azimuth 90°) and edge-on from the
    // front; a floor triangle y = 0 is seen from above (elevation 90°).
    let wall = mesh(
        vec![[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 0.0, 1.0]],
        vec![[0, 1, 2]],
    );
    let floor = mesh(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        vec![[0, 1, 2]],
    );
    let grey = [[128, 128, 128]; 3];
    let mut v = flat_view(100, 100, 0.0);
    v.azimuth_deg = 90.0;
    let n = covered(&render(&wall, &grey, &v).unwrap());
    assert!((n as f64 - 5000.0).abs() < 200.0, "{n}");
    v.azimuth_deg = 0.0;
    v.elevation_deg = 90.0;
    let im = render(&floor, &grey, &v).unwrap();
    let n = covered(&im);
    assert!((n as f64 - 5000.0).abs() < 200.0, "{n}");
    // From above, +z (towards the front viewer) is at the bottom of the picture, +x right:
    // the triangle is the top-left half (it would be the bottom-left half were +z at the top).
    assert_ne!(im.pixel(90, 3), WHITE);
    assert_eq!(im.pixel(90, 97), WHITE);
    // At azimuth 90° the camera is on the +x side, so +z appears on the left: the triangle is
    // the bottom-right half (the bottom-left half were +z on the right).
    let mut v = flat_view(100, 100, 0.0);
    v.azimuth_deg = 90.0;
    let im = render(&wall, &grey, &v).unwrap();
    assert_ne!(im.pixel(97, 5), WHITE);
    assert_eq!(im.pixel(5, 5), WHITE);
}

#[test]
fn an_icosphere_renders_as_a_centred_disc() {
    let sphere = primitives::icosphere(4);
    let colours = vec![[90, 140, 200]; sphere.n_vertices()];
    let view = View {
        width: 300,
        height: 300,
        margin: 0.1,
        ..View::default()
    };
    let im = render(&sphere, &colours, &view).unwrap();
    // The projected bounding box of the vertices fills 240 px; the silhouette is a polygon
    // inscribed in the unit circle, as wide as that box.
    let (lo, hi) = sphere.bounding_box();
    let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    let radius = 240.0 / extent;
    let n = covered(&im) as f64;
    let disc = std::f64::consts::PI * radius * radius;
    assert!(
        (n / disc - 1.0).abs() < 0.02,
        "{n} pixels for a disc of {disc}"
    );
    let (mut sx, mut sy) = (0.0, 0.0);
    for y in 0..300 {
        for x in 0..300 {
            let r = ((x as f64 + 0.5 - 150.0).powi(2) + (y as f64 + 0.5 - 150.0).powi(2)).sqrt();
            let hit = im.pixel(x, y) != WHITE;
            assert!(hit || r >= radius - 2.0, "hole at ({x}, {y})");
            assert!(!hit || r <= radius + 1.0, "outside the disc at ({x}, {y})");
            if hit {
                sx += x as f64 + 0.5;
                sy += y as f64 + 0.5;
            }
        }
    }
    assert!((sx / n - 150.0).abs() < 0.5 && (sy / n - 150.0).abs() < 0.5);
    // Lit mostly from the camera: the middle is bright, the rim darker.
    let brightness = |p: [u8; 3]| p.iter().map(|&c| c as u32).sum::<u32>();
    let centre = brightness(im.pixel(150, 150));
    let rim = brightness(im.pixel(150 + (radius * 0.97) as u32, 150));
    assert!(rim * 10 < centre * 7, "rim {rim} vs centre {centre}");
}

#[test]
fn shading_follows_lamberts_cosine_law_on_both_sides() {
    // A white square tilted by θ about the y axis, lit from the camera: ambient + diffuse cos θ.
    let view = View {
        width: 60,
        height: 60,
        light: [0.0, 0.0, 1.0],
        ambient: 0.2,
        diffuse: 0.8,
        ..View::default()
    };
    let mut previous = 256.0;
    for theta in [0.0f64, 30.0, 60.0, 80.0] {
        let (s, c) = theta.to_radians().sin_cos();
        let corners = [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        let vertices: Vec<[f64; 3]> = corners.iter().map(|&[x, y]| [c * x, y, s * x]).collect();
        for faces in [vec![[0, 1, 2], [0, 2, 3]], vec![[0, 2, 1], [0, 3, 2]]] {
            let m = mesh(vertices.clone(), faces);
            let im = render(&m, &[WHITE; 4], &view).unwrap();
            let value = im.pixel(30, 30)[0] as f64;
            let expected = 255.0 * (0.2 + 0.8 * theta.to_radians().cos());
            assert!(
                (value - expected).abs() <= 1.0,
                "θ = {theta}: {value} vs {expected}"
            );
        }
        let expected = 255.0 * (0.2 + 0.8 * theta.to_radians().cos());
        assert!(expected < previous);
        previous = expected;
    }
}

#[test]
fn bad_input_gives_typed_errors() {
    let m = mesh(
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        vec![[0, 1, 2]],
    );
    let grey = [[128, 128, 128]; 3];
    assert_eq!(
        render(&m, &grey[..2], &View::default()),
        Err(ReportError::ColourCount {
            expected: 3,
            got: 2
        })
    );
    let zero = View {
        width: 0,
        ..View::default()
    };
    assert_eq!(
        render(&m, &grey, &zero),
        Err(ReportError::ImageSize {
            width: 0,
            height: 400
        })
    );
    let nan = View {
        azimuth_deg: f64::NAN,
        ..View::default()
    };
    assert!(matches!(
        render(&m, &grey, &nan),
        Err(ReportError::BadParameter {
            parameter: "view.azimuth_deg",
            ..
        })
    ));
    let margin = View {
        margin: 0.5,
        ..View::default()
    };
    assert!(matches!(
        render(&m, &grey, &margin),
        Err(ReportError::BadParameter {
            parameter: "view.margin",
            ..
        })
    ));
    let dark = View {
        light: [0.0; 3],
        ..View::default()
    };
    assert!(matches!(
        render(&m, &grey, &dark),
        Err(ReportError::BadParameter {
            parameter: "view.light",
            ..
        })
    ));
    // Every vertex in one place: nothing to scale to the image.
    let point = mesh(vec![[0.3, 0.3, 0.3]; 3], vec![[0, 1, 2]]);
    assert_eq!(
        render(&point, &grey, &View::default()),
        Err(ReportError::DegenerateProjection)
    );
    // An empty mesh cannot reach the rasteriser: `Mesh` refuses to exist without vertices/faces.
    assert!(Mesh::new(vec![], vec![]).is_err());
    // A mesh seen edge-on draws nothing, without error.
    let side = View {
        azimuth_deg: 90.0,
        ..View::default()
    };
    let im = render(&m, &grey, &side).unwrap();
    assert_eq!(covered(&im), 0);
}
