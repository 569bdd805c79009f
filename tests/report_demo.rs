//! The report's figures on real data (FAUST_r): a rendered human, front and back, a colour
//! transfer through a map, and a CQC plot of real geodesic errors. The pictures are written to
//! `target/report-demo/` to be looked at; the tests check what can be checked without eyes
//! (silhouette proportions, render time, the CQC ordering of a perfect, a naive and a flipped
//! map).

use cycomatch::report::{
    colour, cqc_png, cqc_svg, render, side_by_side, CqcSeries, PlotOptions, View,
};
use cycomatch::stages::geodesic::GeodesicSolver;
use cycomatch::stages::Mesh;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn faust() -> Option<PathBuf> {
    let dir = cycomatch::data::shared_data_or_skip("report_demo")?.join("FAUST_r");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("report_demo: skipping: {} not found", dir.display());
        None
    }
}

fn out_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/report-demo");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn mesh(dir: &Path, name: &str) -> Mesh {
    cycomatch::io::read_mesh(dir.join("off").join(format!("{name}.off"))).unwrap()
}

/// The rows and columns that hold any non-background pixel: (width, height) of the figure.
fn extent(im: &cycomatch::report::Image) -> (u32, u32) {
    let (mut x0, mut x1, mut y0, mut y1) = (u32::MAX, 0, u32::MAX, 0);
    for y in 0..im.height() {
        for x in 0..im.width() {
            if im.pixel(x, y) != [255; 3] {
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
    }
    (x1 + 1 - x0, y1 + 1 - y0)
}

/// Source vertex → the nearest target vertex in space (a naive map: right where the poses
/// agree, wrong where limbs moved).
fn nearest_vertex_map(source: &Mesh, target: &Mesh) -> Vec<u32> {
    source
        .vertices()
        .iter()
        .map(|p| {
            let d = |q: &[f64; 3]| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>();
            target
                .vertices()
                .iter()
                .enumerate()
                .min_by(|a, b| d(a.1).total_cmp(&d(b.1)))
                .unwrap()
                .0 as u32
        })
        .collect()
}

/// Best of five renders (to say what one costs without another job's noise), in seconds.
fn time_render(m: &Mesh, colours: &[[u8; 3]], view: &View) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        std::hint::black_box(render(m, colours, view).unwrap());
        best = best.min(t.elapsed().as_secs_f64());
    }
    eprintln!(
        "report_demo: render of {} vertices, {} faces at {} x {}: best of 5 {:.1} ms",
        m.n_vertices(),
        m.n_faces(),
        view.width,
        view.height,
        1e3 * best
    );
    best
}

#[test]
fn renders_a_human_front_and_back_fast() {
    let Some(dir) = faust() else { return };
    let m = mesh(&dir, "tr_reg_000");
    let colours = colour::position_colours(&m);
    let front_view = View::default();
    // Generous bounds (the goal is well under 0.1 s): they catch an accidental quadratic, not
    // a busy machine.
    assert!(time_render(&m, &colours, &front_view) < 0.5);
    // The 6890-vertex original FAUST scan, where present.
    let orig = dir.join("../FAUST_orig/off/tr_reg_000.off");
    if orig.is_file() {
        let o = cycomatch::io::read_mesh(&orig).unwrap();
        assert!(time_render(&o, &colour::position_colours(&o), &front_view) < 0.5);
    }
    let front = render(&m, &colours, &front_view).unwrap();
    let back = render(&m, &colours, &View::orbit(400, 400, 180.0, 0.0)).unwrap();
    let side = render(&m, &colours, &View::orbit(400, 400, 90.0, 0.0)).unwrap();
    // A standing human: taller than wide, filling the height less the margins.
    let (w, h) = extent(&front);
    assert!(
        h >= 355 && h as f64 > 1.5 * w as f64,
        "front silhouette {w} x {h}"
    );
    // The back is the mirror image of the front's outline (same width and height within a
    // pixel or two), in other colours: the front's +z half is lighter.
    let (bw, bh) = extent(&back);
    assert!(
        bw.abs_diff(w) <= 3 && bh.abs_diff(h) <= 3,
        "back {bw} x {bh}"
    );
    let mean_lightness = |im: &cycomatch::report::Image| {
        let v: Vec<u32> = im
            .pixels()
            .filter(|&p| p != [255; 3])
            .map(|p| p.iter().map(|&c| c as u32).sum())
            .collect();
        v.iter().sum::<u32>() as f64 / v.len() as f64
    };
    eprintln!(
        "report_demo: mean pixel sum front {:.0}, back {:.0}",
        mean_lightness(&front),
        mean_lightness(&back)
    );
    let figure = side_by_side(&[front, side, back], 10).unwrap();
    let path = out_dir().join("tr_reg_000_front_side_back.png");
    std::fs::write(&path, figure.to_png()).unwrap();
    eprintln!("report_demo: wrote {}", path.display());
}

#[test]
fn colour_transfer_through_a_map_and_its_cqc() {
    let Some(dir) = faust() else { return };
    let (s, t) = (mesh(&dir, "tr_reg_000"), mesh(&dir, "tr_reg_001"));
    let target_colours = colour::position_colours(&t);
    let map = nearest_vertex_map(&s, &t);
    let pulled = colour::pull_back(&target_colours, &map).unwrap();
    let view = View::default();
    let figure = side_by_side(
        &[
            render(&s, &pulled, &view).unwrap(),
            render(&t, &target_colours, &view).unwrap(),
        ],
        10,
    )
    .unwrap();
    std::fs::write(
        out_dir().join("transfer_nn_000_to_001.png"),
        figure.to_png(),
    )
    .unwrap();

    // Geodesic errors on every 25th ground-truth pair (200 marches on the target).
    let read =
        |name: &str, n| cycomatch::io::read_vts(dir.join("corres").join(name), Some(n)).unwrap();
    let s_vts = read("tr_reg_000.vts", s.n_vertices());
    let t_vts = read("tr_reg_001.vts", t.n_vertices());
    let t_sym = read("tr_reg_001.sym.vts", t.n_vertices());
    let solver = GeodesicSolver::new(&t);
    let diameter = solver.approximate_diameter(0, 3).unwrap();
    let (mut naive, mut flipped, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for k in (0..s_vts.len()).step_by(25) {
        let d = solver.distances_from(&[t_vts[k]]).unwrap();
        naive.push(d[map[s_vts[k] as usize] as usize] / diameter);
        flipped.push(d[t_sym[k] as usize] / diameter);
        truth.push(d[t_vts[k] as usize] / diameter);
    }
    let opts = PlotOptions {
        title: "FAUST_r tr_reg_000 → tr_reg_001 (200 ground-truth points)".into(),
        ..PlotOptions::default()
    };
    let curves = [
        CqcSeries::from_errors("ground truth", &truth, opts.r_max, 101).unwrap(),
        CqcSeries::from_errors("nearest vertex in space", &naive, opts.r_max, 101).unwrap(),
        CqcSeries::from_errors("left/right flip", &flipped, opts.r_max, 101).unwrap(),
    ];
    assert!(curves[0].fractions.iter().all(|&f| f == 1.0));
    // The naive map is mostly close; the flip is far almost everywhere but near the symmetry
    // plane.
    let at = |c: &CqcSeries, r: f64| c.fractions[(r / opts.r_max * 100.0).round() as usize];
    assert!(at(&curves[1], 0.05) > at(&curves[2], 0.05));
    std::fs::write(
        out_dir().join("cqc_demo.png"),
        cqc_png(&curves, &opts).unwrap(),
    )
    .unwrap();
    std::fs::write(
        out_dir().join("cqc_demo.svg"),
        cqc_svg(&curves, &opts).unwrap(),
    )
    .unwrap();
}
