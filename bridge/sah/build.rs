//! Builds `shim.cpp`.
//!
//! - `SAH_SDK_DIR` set: compiled against the vendor's `SAHandCtrlApi.h` (in `$SAH_SDK_DIR/include`
//!   or `$SAH_SDK_DIR`) and linked, with the vendor's library (`-l$SAH_SDK_LIB`, default
//!   `SAHandCtrlApi`, from `$SAH_SDK_DIR/lib` or `$SAH_SDK_DIR`), into `libpreshape_sah_shim.so`
//!   in `OUT_DIR` (its path is `preshape_sah_shim::LIBRARY` and a build warning says it).
//! - Otherwise: compiled, not linked, against `stand-in/SAHandCtrlApi.h`, so that every build of
//!   the workspace proves the shim still compiles against the vendor's declared calls.

use std::env;
use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    let here = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    for f in ["shim.cpp", "preshape_sah.h", "stand-in/SAHandCtrlApi.h"] {
        println!("cargo::rerun-if-changed={}", here.join(f).display());
    }
    println!("cargo::rerun-if-env-changed=SAH_SDK_DIR");
    println!("cargo::rerun-if-env-changed=SAH_SDK_LIB");

    let sdk = env::var_os("SAH_SDK_DIR").map(PathBuf::from);
    let include = match &sdk {
        Some(dir) => first_with(dir, &["include", "."], "SAHandCtrlApi.h")
            .unwrap_or_else(|| panic!("SAH_SDK_DIR={}: no SAHandCtrlApi.h in {0}/include or {0}", dir.display())),
        None => here.join("stand-in"),
    };
    let mut build = cc::Build::new();
    build.cpp(true).std("c++17").pic(true).warnings(true).extra_warnings(true).include(&here).include(&include).file(here.join("shim.cpp"));
    let objects = build.compile_intermediates();

    let Some(dir) = sdk else {
        println!("cargo::rustc-env=PRESHAPE_SAH_SHIM_LIBRARY=");
        return;
    };
    let lib_name = env::var("SAH_SDK_LIB").unwrap_or_else(|_| "SAHandCtrlApi".into());
    let lib_dir = first_with(&dir, &["lib", "."], &format!("lib{lib_name}.so"))
        .or_else(|| first_with(&dir, &["lib", "."], &format!("lib{lib_name}.a")))
        .unwrap_or_else(|| {
            panic!("SAH_SDK_DIR={}: no lib{lib_name}.so or .a in {0}/lib or {0} (SAH_SDK_LIB names the library)", dir.display())
        });
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("libpreshape_sah_shim.so");
    let mut link: Command = build.get_compiler().to_command();
    link.arg("-shared").arg("-o").arg(&out).args(&objects);
    link.arg(format!("-L{}", lib_dir.display())).arg(format!("-l{lib_name}")).arg(format!("-Wl,-rpath,{}", lib_dir.display()));
    let status = link.status().unwrap_or_else(|e| panic!("running the linker for the SAH shim: {e}"));
    assert!(status.success(), "linking {} against {} failed: {status}", out.display(), lib_dir.display());
    println!("cargo::rustc-env=PRESHAPE_SAH_SHIM_LIBRARY={}", out.display());
    println!("cargo::warning=built the SAH shim against {}: set [bridge.sah] library = \"{}\"", dir.display(), out.display());
}

/// The first of `dir`'s subfolders `subs` that holds `file`.
fn first_with(dir: &Path, subs: &[&str], file: &str) -> Option<PathBuf> {
    subs.iter().map(|s| dir.join(s)).find(|d| d.join(file).is_file())
}
