//! What a simulated hand's sensors add to a simulator's truth (`[bridge.sensor_noise]`): per
//! channel (a joint's torque, one axis of a fingertip force) a constant bias, drawn once uniformly
//! within `±bias`, and white Gaussian noise on every sample. The embedded simulator and MuJoCo
//! report through it, so that the planner's estimator is tried against sensors that are not
//! perfect; the truth they also publish (`held_by`, `contact_groups`) is left as it is.
//!
//! ```
//! use preshape_bridge::sensing::SensorNoise;
//! use preshape_interfaces::JointStates;
//! let mut noise = SensorNoise::new(&preshape_config::SensorNoise::default());
//! let mut js = JointStates::default();
//! js.hands[0].valid = 1;
//! noise.apply(&mut js);
//! assert!(js.hands[0].torque_nm.iter().any(|&t| t != 0.0));
//! assert_eq!(js.hands[1].torque_nm, [0.0; 17], "an absent hand reports nothing");
//! ```

use preshape_interfaces::{FINGERS, HANDS, JOINTS_PER_HAND, JointStates};
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rand_xorshift::XorShiftRng;

/// Bias and noise of both hands' torque and fingertip force channels. Applying it neither
/// allocates nor locks.
#[derive(Debug, Clone)]
pub struct SensorNoise {
    rng: XorShiftRng,
    torque_sd_nm: f64,
    force_sd_n: f64,
    torque_bias_nm: [[f64; JOINTS_PER_HAND]; HANDS],
    force_bias_n: [[[f64; 3]; FINGERS]; HANDS],
}

impl SensorNoise {
    /// The noise `cfg` describes, its biases drawn from its seed.
    pub fn new(cfg: &preshape_config::SensorNoise) -> Self {
        let mut rng = XorShiftRng::seed_from_u64(cfg.seed);
        let mut within = |bound: f64| if bound > 0.0 { rng.random_range(-bound..=bound) } else { 0.0 };
        let torque_bias_nm = std::array::from_fn(|_| std::array::from_fn(|_| within(cfg.torque_bias_nm)));
        let force_bias_n = std::array::from_fn(|_| std::array::from_fn(|_| std::array::from_fn(|_| within(cfg.force_bias_n))));
        Self { rng, torque_sd_nm: cfg.torque_sd_nm, force_sd_n: cfg.force_sd_n, torque_bias_nm, force_bias_n }
    }

    /// Adds bias and noise to the joint torques and fingertip forces of every hand present.
    pub fn apply(&mut self, joints: &mut JointStates) {
        for (h, hand) in joints.hands.iter_mut().enumerate() {
            if hand.valid != 1 {
                continue;
            }
            for (t, b) in hand.torque_nm.iter_mut().zip(&self.torque_bias_nm[h]) {
                *t += b + self.torque_sd_nm * self.rng.sample::<f64, _>(StandardNormal);
            }
            for (f, b) in hand.fingertip_force_n.iter_mut().zip(&self.force_bias_n[h]) {
                for k in 0..3 {
                    f[k] += b[k] + self.force_sd_n * self.rng.sample::<f64, _>(StandardNormal);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over many samples a channel's mean is its bias (within the bound) and its spread the
    /// configured deviation; no noise leaves the truth untouched.
    #[test]
    fn the_noise_has_the_configured_bias_bound_and_deviation() {
        let cfg = preshape_config::SensorNoise { torque_sd_nm: 0.05, torque_bias_nm: 0.03, force_sd_n: 0.2, force_bias_n: 0.1, seed: 9 };
        let mut noise = SensorNoise::new(&cfg);
        let n = 20_000;
        let (mut sum, mut sq, mut fsum) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let mut js = JointStates::default();
            js.hands[0].valid = 1;
            noise.apply(&mut js);
            let t = js.hands[0].torque_nm[6];
            sum += t;
            sq += t * t;
            fsum += js.hands[0].fingertip_force_n[2][1];
        }
        let mean = sum / n as f64;
        let sd = (sq / n as f64 - mean * mean).sqrt();
        assert!((mean - noise.torque_bias_nm[0][6]).abs() < 0.002, "mean {mean} vs bias {}", noise.torque_bias_nm[0][6]);
        assert!(noise.torque_bias_nm[0][6].abs() <= 0.03);
        assert!((sd - 0.05).abs() < 0.003, "standard deviation {sd}");
        assert!((fsum / n as f64 - noise.force_bias_n[0][2][1]).abs() < 0.008);
        assert!(noise.force_bias_n.iter().flatten().flatten().all(|b| b.abs() <= 0.1));
        let distinct = noise.torque_bias_nm[0].iter().filter(|&&b| b != noise.torque_bias_nm[0][0]).count();
        assert!(distinct > 10, "each channel has its own bias");

        let mut quiet = SensorNoise::new(&preshape_config::SensorNoise::NONE);
        let mut js = JointStates::default();
        js.hands[1].valid = 1;
        js.hands[1].torque_nm[3] = 0.7;
        js.hands[1].fingertip_force_n[0] = [1.0, 2.0, 3.0];
        let before = js;
        quiet.apply(&mut js);
        assert_eq!(js, before);
    }
}
