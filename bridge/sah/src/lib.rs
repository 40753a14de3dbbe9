//! The SAH shim: `shim.cpp` implements `preshape_sah.h` (our C ABI) over the vendor's
//! `CSAHandCtrlApi`; the bridge's `sah` backend loads it at run time. See `build.rs` for how it
//! is built with and without the SDK.

/// Path of the shared library built against the SDK (`SAH_SDK_DIR` set at build time), for
/// `[bridge.sah] library`; `None` when the SDK was absent (the shim was then only compiled,
/// against the stand-in header).
pub const LIBRARY: Option<&str> = match env!("PRESHAPE_SAH_SHIM_LIBRARY").as_bytes() {
    [] => None,
    _ => Some(env!("PRESHAPE_SAH_SHIM_LIBRARY")),
};
