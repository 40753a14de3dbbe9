//! The latency harness in its short mode (what CI runs): every measurement is there, in the
//! printed table, the JSON and the plot, and no message was lost in the transport round trips.
//! The numbers themselves are not asserted (this machine is shared and noisy).

use std::process::Command;

use preshape_tests::{bin, unique_domain};
use serde_json::Value;

fn field<'a>(v: &'a Value, key: &str) -> &'a Value {
    v.get(key).unwrap_or_else(|| panic!("results.json: no {key:?} in {v}"))
}

fn count(summary: &Value) -> u64 {
    field(summary, "count").as_u64().expect("count is a number")
}

#[test]
fn the_harness_measures_everything_in_short_mode() {
    let out = tempfile::tempdir().expect("temp dir");
    let domain = unique_domain("latency");
    let run = Command::new(bin("preshape-latency"))
        .args(["--short", "--domain", &domain, "--out"])
        .arg(out.path())
        .output()
        .expect("start preshape-latency");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "preshape-latency failed: {}\n{stdout}\n{}", run.status, String::from_utf8_lossy(&run.stderr));

    let text = std::fs::read_to_string(out.path().join("results.json")).expect("results.json written");
    let r: Value = serde_json::from_str(&text).expect("results.json is JSON");
    assert!(field(field(&r, "machine"), "cpus").as_u64().is_some_and(|n| n >= 1));

    // Every transport in both wake-up modes, with the same payload, all pings answered.
    let rts = field(&r, "round_trips").as_array().expect("round_trips");
    for wake in ["spin", "event"] {
        for transport in ["project", "iceoryx2", "uds", "tcp"] {
            let m = rts
                .iter()
                .find(|m| m["wake"] == wake && m["transport"] == transport)
                .unwrap_or_else(|| panic!("no {transport} round trip with {wake}"));
            assert_eq!(m["lost"], 0, "{transport} {wake}: lost pings");
            assert_eq!(count(&m["summary"]), 3000, "{transport} {wake}: samples");
            assert_eq!(
                (m["ping_bytes"].as_u64(), m["pong_bytes"].as_u64()),
                (
                    Some(std::mem::size_of::<preshape_interfaces::JointStates>() as u64),
                    Some(std::mem::size_of::<preshape_interfaces::Command>() as u64)
                )
            );
            for q in ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"] {
                assert!(m["summary"][q].as_f64().is_some_and(|v| v > 0.0), "{transport} {wake}: {q}");
            }
            let p = &m["summary"];
            assert!(p["p50_us"].as_f64() <= p["p99_us"].as_f64() && p["p99_us"].as_f64() <= p["max_us"].as_f64());
        }
        // The control round trip through the planner daemon, alone, with a viewer attached, and
        // in task mode driving the simulator (its first 2 s in the short mode): samples, compute
        // and transport share.
        for via in ["shared memory", "viewer attached", "task mode"] {
            let c = field(&r, "control")
                .as_array()
                .expect("control")
                .iter()
                .find(|c| c["wake"] == wake && c["via"] == via)
                .unwrap_or_else(|| panic!("no control round trip with {wake}, {via}"));
            let n = count(&c["round_trip"]);
            assert_eq!(n + c["late"].as_u64().expect("late"), 2000, "{wake}: every control cycle counted");
            assert_eq!(c["cycles"].as_u64(), Some(2000), "{wake}: cycles");
            assert!(c["planner_missed_states"].as_u64().is_some(), "{wake}: the planner's missed states recorded");
            // How many came back within the period depends on the machine's load: not asserted.
            assert!(n > 0, "{wake}: no control round trip came back within the period");
            assert!(count(&c["compute"]) > 0 && count(&c["transport_share"]) > 0);
        }
    }
    // The fixed-rate loop at every default rate in both modes.
    let loops = field(&r, "loops").as_array().expect("loops");
    for rate in [1000.0, 500.0, 2000.0] {
        for wake in ["spin", "event"] {
            let l = loops.iter().find(|l| l["rate_hz"].as_f64() == Some(rate) && l["wake"] == wake).expect("loop measurement");
            assert_eq!(l["cycles"].as_f64(), Some(rate * 0.5), "{rate} Hz {wake}: cycles");
            assert!(count(&l["lateness"]) > 0 && count(&l["period_error"]) > 0);
        }
    }
    // Ratios to the baselines, each with its value; the targets named.
    let ratios = field(&r, "ratios").as_array().expect("ratios");
    for name in [
        "project / raw iceoryx2 round trip, p99",
        "tcp loopback / project round trip, p99",
        "transport share of the control round trip, p99",
        "planner compute p99, viewer attached / without",
        "planner compute p99 in task mode, share of the period",
        "planner compute p99, task mode / reach",
    ] {
        assert!(ratios.iter().any(|x| x["name"] == name && x["value"].as_f64().is_some()), "ratio {name:?} missing");
        assert!(stdout.contains(name), "ratio {name:?} not printed");
    }
    let png = std::fs::read(out.path().join("latency.png")).expect("latency.png written");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000, "a PNG with something drawn ({} bytes)", png.len());
}
