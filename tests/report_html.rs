//! `cycomatch report`: one self-contained HTML file that opens offline, checked as text and
//! rendered in headless Chromium (Debian's `chromium`, see `tests/common/browser.rs`): the
//! screenshot is not blank and the browser's DOM has the tables and pictures. The real-data
//! version (a FAUST_r subject) is the last step of `pipeline_real.rs`.

mod common;

use common::browser;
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

    let Some(exe) = browser::chromium("report_html") else {
        return;
    };
    let dom = browser::dump_dom(&exe, tmp.path(), &path);
    assert!(
        dom.contains("<table id=\"methods\">"),
        "Chromium's DOM lacks the methods table"
    );
    assert_eq!(dom.matches("<img ").count(), 12);
    assert!(dom.contains("<svg"));
    browser::screenshot(&exe, tmp.path(), &path, 1280, 3000).assert_has_content();
}
