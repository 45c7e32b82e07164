//! `fovea devices`: every V4L2 capture device with its formats, sizes, frame rates and
//! controls, then (feature `libcamera`) every libcamera camera with its id (the
//! `libcamera:<id>` source spec), formats, sizes and controls.

use super::{print_json, print_out};
use anyhow::Result;
use clap::Args;

#[derive(Debug, Args)]
pub struct DevicesArgs {
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[cfg(feature = "v4l2")]
pub fn run(args: DevicesArgs) -> Result<()> {
    use fovea::source::v4l2::{list_devices, ControlKind};
    let (devices, errors) = list_devices();
    if args.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            devices: &'a [fovea::source::v4l2::DeviceListing],
            errors: Vec<(String, String)>,
            libcamera: serde_json::Value,
        }
        return print_json(&Out {
            devices: &devices,
            errors: errors
                .iter()
                .map(|(p, e)| (p.display().to_string(), e.clone()))
                .collect(),
            libcamera: libcamera_json(),
        });
    }
    let mut out = String::new();
    for (path, e) in &errors {
        out.push_str(&format!("{}: cannot open: {e}\n", path.display()));
    }
    if devices.is_empty() {
        out.push_str("no V4L2 capture devices found\n");
        libcamera_text(&mut out);
        return print_out(&out);
    }
    for d in &devices {
        out.push_str(&format!(
            "{}: {} (driver {}, bus {})\n",
            d.path, d.caps.card, d.caps.driver, d.caps.bus
        ));
        for f in &d.formats {
            out.push_str(&format!(
                "  {} ({})\n",
                f.format.fourcc.to_string().trim_end(),
                f.format.description
            ));
            for (size, rates) in &f.sizes {
                let rates: Vec<String> = rates.iter().map(ToString::to_string).collect();
                out.push_str(&format!("    {size}: {}\n", rates.join(", ")));
            }
        }
        if !d.controls.is_empty() {
            out.push_str("  controls:\n");
        }
        for c in &d.controls {
            let range = match c.kind {
                ControlKind::Menu => c
                    .menu
                    .iter()
                    .map(|(i, l)| format!("{i}={l}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                _ => format!("{}..={} step {}", c.minimum, c.maximum, c.step),
            };
            out.push_str(&format!(
                "    {:<32} {range} (default {}){}{}\n",
                c.key(),
                c.default,
                if c.read_only { " read-only" } else { "" },
                if c.inactive { " inactive" } else { "" }
            ));
        }
    }
    libcamera_text(&mut out);
    print_out(&out)
}

/// The libcamera cameras, as JSON: `{"cameras": [...]}`, or `{"error": "..."}` when
/// libcamera could not be asked, or `null` in a build without the feature.
fn libcamera_json() -> serde_json::Value {
    #[cfg(feature = "libcamera")]
    {
        match fovea::source::libcamera::list_cameras() {
            Ok(c) => serde_json::json!({ "cameras": c }),
            Err(e) => serde_json::json!({ "error": fovea::error::Chain(&e).to_string() }),
        }
    }
    #[cfg(not(feature = "libcamera"))]
    serde_json::Value::Null
}

/// The libcamera section of the text listing (nothing in a build without the feature).
fn libcamera_text(out: &mut String) {
    #[cfg(feature = "libcamera")]
    {
        use fovea::source::libcamera::{fmt_num, list_cameras, ControlKind};
        let cameras = match list_cameras() {
            Ok(c) => c,
            Err(e) => {
                out.push_str(&format!("libcamera: {}\n", fovea::error::Chain(&e)));
                return;
            }
        };
        if cameras.is_empty() {
            out.push_str("no libcamera cameras found\n");
            return;
        }
        for c in &cameras {
            let model = if c.model.is_empty() {
                String::new()
            } else {
                format!(" ({})", c.model)
            };
            out.push_str(&format!("{}{model}\n", c.spec));
            for f in &c.formats {
                let name = match f.fourcc {
                    Some(v) => format!("{} (libcamera {})", v.to_string().trim_end(), f.libcamera),
                    None => format!("{} (not decoded by fovea)", f.libcamera),
                };
                let (minw, minh, maxw, maxh, hs, vs) = f.range;
                let sizes = if f.sizes.is_empty() {
                    format!("{minw}x{minh}-{maxw}x{maxh} step {hs}x{vs}")
                } else {
                    f.sizes
                        .iter()
                        .map(|(w, h)| format!("{w}x{h}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                out.push_str(&format!("  {name}: {sizes}\n"));
            }
            if !c.controls.is_empty() {
                out.push_str("  controls:\n");
            }
            for k in &c.controls {
                let range = match k.kind {
                    ControlKind::Other => "(not settable)".to_string(),
                    _ if k.array => "(array, not settable)".to_string(),
                    _ => format!(
                        "{}..={} (default {})",
                        fmt_num(k.min),
                        fmt_num(k.max),
                        fmt_num(k.default)
                    ),
                };
                out.push_str(&format!("    {:<32} {range}\n", k.key()));
            }
        }
    }
    #[cfg(not(feature = "libcamera"))]
    let _ = out;
}

#[cfg(not(feature = "v4l2"))]
pub fn run(args: DevicesArgs) -> Result<()> {
    if args.json {
        return print_json(
            &serde_json::json!({ "devices": [], "errors": [], "libcamera": libcamera_json() }),
        );
    }
    let mut out = String::from(
        "no V4L2 capture devices found (this fovea was built without the `v4l2` feature)\n",
    );
    libcamera_text(&mut out);
    print_out(&out)
}
