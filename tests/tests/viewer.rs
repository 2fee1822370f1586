//! The viewer opens on a useful picture: a demo's two recordings merged and
//! opened in the Rerun viewer (0.36.3, the crate's version) under Xvfb with
//! Mesa's software renderer, a screenshot taken, and the picture read back.
//! The 3-D view (the left two fifths of the window, the layout the sites
//! send) must show both arms from outside them: the slave's light grey and
//! the master's blue each cover part of the view and lie clear of its edges
//! (from a camera inside the arms they run to the edge), and the plots
//! beside it are drawn.

use std::path::Path;
use std::process::Command;

/// Mesa's llvmpipe lacks float render targets the viewer asks for unless told (PITFALLS).
const MESA_OVERRIDE: &str =
    "+GL_EXT_color_buffer_float +GL_EXT_float_blend +GL_ARB_color_buffer_float";
const WIDTH: u32 = 1600;
const HEIGHT: u32 = 1000;

fn have(program: &str, arg: &str) -> bool {
    Command::new(program)
        .arg(arg)
        .output()
        .is_ok_and(|o| o.status.success())
}

/// An RGB picture.
struct Picture {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Picture {
    fn read(path: &Path) -> Picture {
        let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
        let mut decoder = png::Decoder::new(file);
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.color_type.samples();
        let (w, h) = (info.width as usize, info.height as usize);
        let mut rgb = Vec::with_capacity(w * h * 3);
        for px in buf[..info.buffer_size()].chunks(channels) {
            rgb.extend_from_slice(&px[..3]);
        }
        Picture { w, h, rgb }
    }

    /// The pixels of the part `x0..x1`, `y0..y1` (fractions of the picture).
    fn region(&self, x0: f64, x1: f64, y0: f64, y1: f64) -> Vec<[u8; 3]> {
        let (xa, xb) = ((x0 * self.w as f64) as usize, (x1 * self.w as f64) as usize);
        let (ya, yb) = ((y0 * self.h as f64) as usize, (y1 * self.h as f64) as usize);
        let mut out = Vec::new();
        for y in ya..yb {
            for x in xa..xb {
                let i = 3 * (y * self.w + x);
                out.push([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]);
            }
        }
        out
    }
}

/// The part of the view `x0..x1`, `y0..y1` (fractions of the picture) that
/// the pixels `pred` holds for span, as fractions of that view: (x min, x
/// max, y min, y max); None when there are none.
fn span(
    p: &Picture,
    (x0, x1, y0, y1): (f64, f64, f64, f64),
    pred: impl Fn(i32, i32, i32) -> bool,
) -> Option<(f64, f64, f64, f64)> {
    let (xa, xb) = ((x0 * p.w as f64) as usize, (x1 * p.w as f64) as usize);
    let (ya, yb) = ((y0 * p.h as f64) as usize, (y1 * p.h as f64) as usize);
    let mut out: Option<(f64, f64, f64, f64)> = None;
    for y in ya..yb {
        for x in xa..xb {
            let i = 3 * (y * p.w + x);
            let (r, g, b) = (p.rgb[i] as i32, p.rgb[i + 1] as i32, p.rgb[i + 2] as i32);
            if pred(r, g, b) {
                let fx = (x - xa) as f64 / (xb - xa) as f64;
                let fy = (y - ya) as f64 / (yb - ya) as f64;
                let o = out.get_or_insert((fx, fx, fy, fy));
                *o = (o.0.min(fx), o.1.max(fx), o.2.min(fy), o.3.max(fy));
            }
        }
    }
    out
}

/// The slave's light grey and the master's blue.
fn slave_colour(r: i32, g: i32, b: i32) -> bool {
    r > 150 && g > 150 && b > 150 && (r - b).abs() < 25
}

fn master_colour(r: i32, g: i32, b: i32) -> bool {
    b > r + 50 && b > g + 25
}

/// Share of `px` that `pred` holds for.
fn share(px: &[[u8; 3]], pred: impl Fn(i32, i32, i32) -> bool) -> f64 {
    px.iter()
        .filter(|p| pred(p[0] as i32, p[1] as i32, p[2] as i32))
        .count() as f64
        / px.len() as f64
}

/// Colours in `px`, quantised to 16 levels a channel.
fn colours(px: &[[u8; 3]]) -> usize {
    let mut seen = std::collections::HashSet::new();
    for p in px {
        seen.insert((p[0] >> 4, p[1] >> 4, p[2] >> 4));
    }
    seen.len()
}

#[test]
fn the_viewer_opens_on_both_arms_framed_and_the_plots() {
    if !have("xvfb-run", "--help") || !have("rerun", "--version") {
        return teleop_tests::skip("xvfb-run or the rerun CLI is missing");
    }
    let _one = teleop_tests::serial();
    let dir = std::env::temp_dir().join(format!("teleop-viewer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let stem = dir.join("shot.rrd");
    let run = teleop_tests::run_demo(&[
        "--scenario".as_ref(),
        "config/scenarios/wall.toml".as_ref(),
        "--duration".as_ref(),
        "3".as_ref(),
        "--rerun".as_ref(),
        std::ffi::OsStr::new(&format!("save={}", stem.display())),
    ]);
    assert!(run.summary.verdict.is_clean(), "{}", run.stdout);
    let (op, re) = (dir.join("shot-operator.rrd"), dir.join("shot-remote.rrd"));
    assert!(op.is_file() && re.is_file(), "{}", run.stdout);
    // One file: a software renderer loads two slowly, and the shot would miss the end.
    let merged = dir.join("merged.rrd");
    let out = Command::new("rerun")
        .args(["rrd", "merge"])
        .arg(&op)
        .arg(&re)
        .arg("-o")
        .arg(&merged)
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let shot = dir.join("shot.png");
    let screen = format!("-screen 0 {WIDTH}x{HEIGHT}x24");
    let size = format!("{WIDTH}x{HEIGHT}");
    let mut viewer = Command::new("timeout");
    viewer
        .args(["120", "xvfb-run", "-a", "-s", &screen, "rerun"])
        .arg(&merged)
        .args([
            "--bind",
            "127.0.0.1",
            "--window-size",
            &size,
            "--screenshot-to",
        ])
        .arg(&shot)
        .env("MESA_EXTENSION_OVERRIDE", MESA_OVERRIDE);
    let start = std::time::Instant::now();
    let out = viewer.output().unwrap();
    // The viewer may panic on its way out after saving (rc 102): the picture counts.
    assert!(
        shot.is_file(),
        "no screenshot after {:?} ({:?}):\n{}",
        start.elapsed(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    println!("screenshot in {:.1?}", start.elapsed());
    let p = Picture::read(&shot);
    // --window-size is in logical points: the picture may be scaled by the display.
    assert!(
        p.w >= WIDTH as usize && p.h >= HEIGHT as usize,
        "{}x{}",
        p.w,
        p.h
    );
    let scene = p.region(0.02, 0.38, 0.10, 0.70);
    let plots = p.region(0.45, 0.98, 0.10, 0.70);
    let slave = share(&scene, slave_colour);
    let master = share(&scene, master_colour);
    // The whole 3-D view (left two fifths, between the top bar and the time
    // panel): the arms lie inside it, clear of its edges. From a camera
    // inside the arms (the layout before this test) they ran to the view's
    // edge (x up to 0.999 of it); framed, they span about 0.3–0.6.
    let view = (0.0, 0.40, 0.055, 0.75);
    let arms = span(&p, view, |r, g, b| {
        slave_colour(r, g, b) || master_colour(r, g, b)
    })
    .expect("no arm in the 3-D view");
    println!(
        "arms span x {:.2}–{:.2}, y {:.2}–{:.2} of the 3-D view",
        arms.0, arms.1, arms.2, arms.3
    );
    assert!(
        arms.0 > 0.05 && arms.1 < 0.95 && arms.2 > 0.05 && arms.3 < 0.95,
        "the arms run to the 3-D view's edge: the camera is inside or too close ({arms:?})"
    );
    assert!(arms.1 - arms.0 > 0.1, "the arms are a speck: {arms:?}");
    let (scene_colours, plot_colours) = (colours(&scene), colours(&plots));
    println!(
        "3-D view: slave {:.1} %, master {:.1} %, {scene_colours} colours; plots: {plot_colours} colours",
        100.0 * slave,
        100.0 * master
    );
    assert!(scene_colours > 40, "the 3-D view is all but empty");
    assert!(
        (0.003..0.35).contains(&slave),
        "the slave covers {:.1} % of the 3-D view: not drawn, or the camera is inside it",
        100.0 * slave
    );
    assert!(
        (0.002..0.35).contains(&master),
        "the master covers {:.1} % of the 3-D view: not drawn, or the camera is inside it",
        100.0 * master
    );
    assert!(plot_colours > 20, "the plots are not drawn");
    let keep = std::env::var_os("TELEOP_KEEP_SCREENSHOT").is_some();
    if keep {
        println!("kept {}", shot.display());
    } else {
        let _ = std::fs::remove_dir_all(&dir);
    }
}
