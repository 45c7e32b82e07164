//! Golden checksums: small views of the procedural scene through the example calibration
//! (64 × 48), every kernel. A change in any pixel changes a checksum. After an intended
//! change, regenerate with `FOVEA_BLESS=1 cargo test --test views_golden` and review the
//! PNGs it writes to `target/golden-views/`.

// A test crate: helpers outside #[test] functions may unwrap too.
#![allow(clippy::unwrap_used)]

use fovea::calib::Calibration;
use fovea::remap::{Image, InputLayout, Interp, PixelKind};
use fovea::view::{parse_config, View};
use std::fmt::Write;
use std::path::Path;

const CONFIG: &str = "ViewConfig(views: [
    (adwaf: (rmax_px: 20.0), kind: Whole()),
    (adwaf: (rmax_px: 20.0), kind: Fovea()),
    (adwaf: (rmax_px: 20.0), kind: ParaFovea(sectors: Some(48))),
    (adwaf: (rmax_px: 20.0), kind: Polar(sectors: Some(48))),
    (kind: Rf(layout: sandini, n0: 16)),
])";

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn write_pgm_like_png(img: &Image, path: &Path) {
    let color = match img.kind {
        PixelKind::Gray8 => image::ColorType::L8,
        PixelKind::Rgb8 => image::ColorType::Rgb8,
    };
    image::save_buffer(path, &img.data, img.width as u32, img.height as u32, color).unwrap();
}

#[test]
fn small_views_match_their_golden_checksums() {
    let text = include_str!("../calib/example-waf.ron");
    let calib = Calibration::from_ron(text, Path::new("example-waf.ron"))
        .unwrap()
        .for_frame(64, 48)
        .unwrap();
    let cam = calib.camera();
    let frame = fovea::view::scene::render(&cam, PixelKind::Rgb8).unwrap();
    let cfg = parse_config(CONFIG).unwrap();
    let bless = std::env::var_os("FOVEA_BLESS").is_some();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/golden-views");
    if bless {
        std::fs::create_dir_all(&dir).unwrap();
    }
    let mut lines = format!("frame {:016x}\n", fnv1a(&frame.data));
    for kind in [PixelKind::Gray8, PixelKind::Rgb8] {
        let src = frame.to_kind(kind);
        let s = src.as_ref();
        for spec in &cfg.views {
            let view = View::new(spec, &cam).unwrap();
            let lut = view.lut().unwrap();
            for interp in [
                Interp::Nearest,
                Interp::BilinearF32,
                Interp::FIXED,
                Interp::Area,
            ] {
                let plan = view
                    .remapper(&lut, interp, InputLayout::of(&s), [0; 3])
                    .unwrap();
                let mut out = Image::new(view.width(), view.height(), kind).unwrap();
                plan.run(&s, &mut out.as_mut()).unwrap();
                let name = format!("{}-{}-{}", view.name(), interp.name(), kind);
                writeln!(
                    lines,
                    "{name} {}x{} {:016x}",
                    out.width,
                    out.height,
                    fnv1a(&out.data)
                )
                .unwrap();
                if bless {
                    write_pgm_like_png(&out, &dir.join(format!("{name}.png")));
                }
            }
        }
    }
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/views.txt");
    if bless {
        std::fs::write(&golden, &lines).unwrap();
        return;
    }
    let want =
        std::fs::read_to_string(&golden).expect("tests/golden/views.txt (FOVEA_BLESS=1 writes it)");
    for (got, want) in lines.lines().zip(want.lines()) {
        assert_eq!(
            got, want,
            "golden mismatch (FOVEA_BLESS=1 regenerates after review)"
        );
    }
    assert_eq!(lines.lines().count(), want.lines().count());
}
