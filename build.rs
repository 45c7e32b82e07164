//! Build script: only the `libcamera` feature does anything here. It compiles
//! src/source/libcamera/controls.cpp, the small C++ shim that reads a camera's control
//! descriptions (the `libcamera` crate 0.3 has no binding for `ControlInfoMap`), against
//! the libcamera that pkg-config finds (the same one libcamera-sys links).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "libcamera")]
    libcamera_shim();
}

#[cfg(feature = "libcamera")]
fn libcamera_shim() {
    let src = "src/source/libcamera/controls.cpp";
    println!("cargo:rerun-if-changed={src}");
    let lib = match pkg_config::Config::new()
        .atleast_version("0.3")
        .cargo_metadata(false)
        .probe("libcamera")
    {
        Ok(lib) => lib,
        Err(e) => {
            // A build script's way to fail: the message is shown as the build error.
            eprintln!(
                "feature `libcamera` needs libcamera >= 0.3 (Debian 12: libcamera-dev from \
                 bookworm-backports; scripts/setup-system.sh installs it): {e}"
            );
            std::process::exit(1);
        }
    };
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .warnings(true)
        .includes(&lib.include_paths)
        .file(src)
        .compile("fovea_libcamera_controls");
}
