//! Headless Chromium for the report tests: find it, run it as this machine kind's probe does,
//! and check what it rendered.
//!
//! Chromium is `$CHROMIUM`, `chromium` or `chromium-browser` on the PATH. Without it the
//! browser checks say so and are skipped, unless `CYCOMATCH_REQUIRE_CHROMIUM=1` (set by
//! `.ci/run`, which installs it), when its absence is a failure.

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn chromium(test: &str) -> Option<PathBuf> {
    let candidates: Vec<PathBuf> = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(["chromium", "chromium-browser"].map(PathBuf::from))
        .collect();
    let found = candidates.into_iter().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    });
    if found.is_none() {
        let required = std::env::var("CYCOMATCH_REQUIRE_CHROMIUM").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "CYCOMATCH_REQUIRE_CHROMIUM=1 but no chromium was found (install Debian's chromium)"
        );
        eprintln!(
            "SKIPPED the browser half of {test}: no chromium on this machine \
             (apt-get install chromium, or set CHROMIUM=/path/to/chrome)"
        );
    }
    found
}

/// No network chatter, no GPU, a fresh profile in `profile`.
fn command(exe: &Path, profile: &Path) -> Command {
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

/// The DOM of `page` as Chromium parsed it.
pub fn dump_dom(exe: &Path, scratch: &Path, page: &Path) -> String {
    let o = command(exe, &scratch.join("profile-dom"))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// What a screenshot holds: pixel count, and how many are not white, strongly coloured, and
/// how many distinct (4-bit-per-channel) colours.
pub struct Screenshot {
    pub pixels: usize,
    pub non_white: usize,
    pub saturated: usize,
    pub colours: usize,
}

impl Screenshot {
    /// A page with text, coloured meshes and plot curves on white, not a blank or error page.
    pub fn assert_has_content(&self) {
        assert!(
            self.non_white * 20 > self.pixels,
            "the screenshot is almost blank: {} of {} pixels not white",
            self.non_white,
            self.pixels
        );
        assert!(
            self.saturated * 100 > self.pixels,
            "no coloured meshes or curves: {} of {}",
            self.saturated,
            self.pixels
        );
        assert!(self.colours > 100, "only {} colours", self.colours);
    }
}

/// Screenshot of `page` at `width × height`, saved to `scratch/shot.png` and summarised.
pub fn screenshot(exe: &Path, scratch: &Path, page: &Path, width: u32, height: u32) -> Screenshot {
    let shot = scratch.join("shot.png");
    let o = command(exe, &scratch.join("profile-shot"))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("--window-size={width},{height}"))
        .arg(format!("file://{}", page.display()))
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
    let non_white = pixels.iter().filter(|p| p.iter().any(|&c| c < 235)).count();
    let saturated = pixels
        .iter()
        .filter(|p| {
            let (lo, hi) = (*p.iter().min().unwrap(), *p.iter().max().unwrap());
            hi as i32 - lo as i32 > 60
        })
        .count();
    let colours: std::collections::HashSet<[u8; 3]> = pixels
        .iter()
        .map(|p| [p[0] & 0xf0, p[1] & 0xf0, p[2] & 0xf0])
        .collect();
    Screenshot {
        pixels: pixels.len(),
        non_white,
        saturated,
        colours: colours.len(),
    }
}
