/// With the package's `mujoco` feature, its binaries, tests and benches find libmujoco at run
/// time where the build found it (`MUJOCO_DYNAMIC_LINK_DIR`, set by .cargo/config.toml): an rpath.
/// The build scripts of every package that links MuJoCo include this one file.
fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some()
        && let Ok(dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
    {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
