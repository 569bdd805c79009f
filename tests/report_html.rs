//! `cycomatch report`: one self-contained HTML file that opens offline, checked as text and
//! rendered in headless Chromium (Debian's `chromium`): the screenshot is not blank and the
//! browser's DOM has the tables and pictures.
//!
//! Chromium is found as `$CHROMIUM`, `chromium` or `chromium-browser` on the PATH. Without it
//! the browser part says so and is skipped, unless `CYCOMATCH_REQUIRE_CHROMIUM=1` (set by
//! `.ci/run`, which installs it), when its absence is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

const SMALL: &[&str] = &[
    "--set",
    "collection.synthetic.shapes=4",
    "--set",
    "collection.synthetic.subdivisions=3",
    "--set",
    "eigenbasis.k=40",
    "--set",
    "refine.k=40",
    "--set",
    "zoomout.k_end=30",
];

fn chromium() -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(["chromium", "chromium-browser"].map(PathBuf::from))
        .collect();
    candidates.into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// Headless Chromium as the probe of this machine kind runs it: no network chatter, no GPU,
/// a fresh profile.
fn chromium_command(exe: &Path, profile: &Path) -> Command {
    let mut c = Command::new(exe);
    c.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

fn make_report(dir: &Path) -> PathBuf {
    let out = dir.join("report.html");
    let o = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(["report", "--quiet", "-o"])
        .arg(&out)
        .args(SMALL)
        .env_remove("CYCOMATCH_CACHE")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "report failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

#[test]
fn report_is_self_contained_and_renders_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    let path = make_report(tmp.path());
    let html = std::fs::read_to_string(&path).unwrap();

    // Text checks: the tables, the plot, the pictures, and nothing fetched from elsewhere.
    for id in ["methods", "stages", "edges"] {
        assert!(
            html.contains(&format!("<table id=\"{id}\">")),
            "no {id} table"
        );
    }
    for method in ["initial", "pairwise", "refined"] {
        assert!(
            html.contains(&format!("<td>{method}</td>")),
            "no {method} row"
        );
    }
    assert!(html.contains("<svg"), "no inline CQC plot");
    let pictures = html.matches("src=\"data:image/png;base64,").count();
    // 3 edges × 3 methods, and one cycle × 3 methods.
    assert_eq!(pictures, 12, "colour-transfer pictures");
    for attr in ["src=\"http", "href=\"http", "src=\"//", "url(http"] {
        assert!(
            !html.contains(attr),
            "the report refers to an outside resource ({attr})"
        );
    }

    let Some(exe) = chromium() else {
        let required = std::env::var("CYCOMATCH_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "CYCOMATCH_REQUIRE_CHROMIUM=1 but no chromium was found (install Debian's chromium)"
        );
        eprintln!(
            "SKIPPED the browser half of report_html: no chromium on this machine \
             (apt-get install chromium, or set CHROMIUM=/path/to/chrome)"
        );
        return;
    };
    let url = format!("file://{}", path.display());

    // The DOM as the browser parsed it.
    let dom = chromium_command(&exe, &tmp.path().join("profile-dom"))
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.contains("<table id=\"methods\">"),
        "Chromium's DOM lacks the methods table"
    );
    assert_eq!(dom.matches("<img ").count(), 12);
    assert!(dom.contains("<svg"));

    // A screenshot: a white page with dark text, coloured meshes and plot curves on it.
    let shot = tmp.path().join("shot.png");
    let o = chromium_command(&exe, &tmp.path().join("profile-shot"))
        .arg(format!("--screenshot={}", shot.display()))
        .arg("--window-size=1280,3000")
        .arg(&url)
        .output()
        .unwrap();
    assert!(
        o.status.success() && shot.exists(),
        "screenshot failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    let pixels: Vec<[u8; 3]> = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let total = pixels.len();
    let non_white = pixels.iter().filter(|p| p.iter().any(|&c| c < 235)).count();
    let saturated = pixels
        .iter()
        .filter(|p| {
            let (lo, hi) = (*p.iter().min().unwrap(), *p.iter().max().unwrap());
            hi as i32 - lo as i32 > 60
        })
        .count();
    let distinct: std::collections::HashSet<[u8; 3]> = pixels
        .iter()
        .map(|p| [p[0] & 0xf0, p[1] & 0xf0, p[2] & 0xf0])
        .collect();
    assert!(
        non_white * 20 > total,
        "the screenshot is almost blank: {non_white} of {total} pixels not white"
    );
    assert!(
        saturated * 100 > total,
        "no coloured meshes or curves: {saturated} of {total}"
    );
    assert!(distinct.len() > 100, "only {} colours", distinct.len());
}
