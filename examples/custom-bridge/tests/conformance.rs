//! The delayed hand passes the same conformance suite as the built-in backends.

use custom_bridge::{DelayedHand, DelayedSettings};
use preshape_bridge::conformance::{self, CountingAllocator, Options};
use preshape_config::{DEFAULT_CONFIG, Setup};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn the_delayed_hand_conforms() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let settings = DelayedSettings { delay_ms: 20.0 };
    let report = conformance::run("delayed", &setup, &Options::default(), |s| DelayedHand::new(s, &settings).expect("hand"));
    println!("{report}");
    report.assert_passed();
}

/// On arms too: the same checks with the arms' joints judged like the hands' and the hands' bases
/// where the arms put them, for the 6-joint UR5 and the 7-joint Panda.
#[test]
fn the_delayed_hand_on_arms_conforms() {
    for config in [preshape_config::UR5_ARMS_CONFIG, preshape_config::PANDA_ARMS_CONFIG] {
        let setup = Setup::load(config).expect("the arms' configuration");
        let settings = DelayedSettings { delay_ms: 20.0 };
        let report = conformance::run("delayed on arms", &setup, &Options::default(), |s| DelayedHand::new(s, &settings).expect("hand"));
        println!("{config}: {report}");
        report.assert_passed();
    }
}

#[test]
fn a_bad_delay_names_the_key_and_the_value() {
    let setup = Setup::load(DEFAULT_CONFIG).expect("default config");
    let err = DelayedHand::new(&setup, &DelayedSettings { delay_ms: f64::NAN }).expect_err("NaN delay");
    let text = err.to_string();
    assert!(text.contains("bridge.custom.delayed.delay_ms") && text.contains("NaN"), "{text}");
}
