//! [`Config::validate`] and the checks that need the hand models.

use std::path::Path;

use preshape_interfaces::JOINT_NAMES;
use preshape_model::HandModel;
use preshape_model::arm::ArmModel;

use crate::{ArmConfig, Config, ConfigError, PoseConfig};

struct Check<'a> {
    file: &'a Path,
}

impl Check<'_> {
    fn fail(&self, key: impl Into<String>, value: impl ToString, reason: impl Into<String>) -> ConfigError {
        ConfigError::Invalid { file: self.file.to_path_buf(), key: key.into(), value: value.to_string(), reason: reason.into() }
    }

    fn finite(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() { Ok(v) } else { Err(self.fail(key, v, "must be a finite number")) }
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 { Ok(v) } else { Err(self.fail(key, v, "must be a finite number greater than 0")) }
    }

    /// A flap's opening angle: within a turn, and beyond `crushed_rad`, where a crushed flap
    /// already stands.
    fn open_angle(&self, key: &str, v: f64, crushed_rad: f64) -> Result<f64, ConfigError> {
        self.in_range(key, v, 0.05, 2.5)?;
        if v <= crushed_rad {
            let why = format!("must exceed scene.box.crushed_flap_rad ({crushed_rad}): a crushed flap stands that far out");
            return Err(self.fail(key, v, why));
        }
        Ok(v)
    }

    fn in_range(&self, key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= lo && v <= hi { Ok(v) } else { Err(self.fail(key, v, format!("must lie in [{lo}, {hi}]"))) }
    }

    fn finite3(&self, key: &str, v: &[f64]) -> Result<(), ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.finite(&format!("{key}[{i}]"), *x)?;
        }
        Ok(())
    }

    fn positive3(&self, key: &str, v: &[f64]) -> Result<(), ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.positive(&format!("{key}[{i}]"), *x)?;
        }
        Ok(())
    }

    fn pose(&self, key: &str, p: &PoseConfig) -> Result<(), ConfigError> {
        self.finite3(&format!("{key}.position_m"), &p.position_m)?;
        self.finite3(&format!("{key}.rpy_rad"), &p.rpy_rad)
    }

    /// `[hands.<side>.arm]` before its URDF is read: names and poses.
    fn arm(&self, side: &str, a: &ArmConfig) -> Result<(), ConfigError> {
        let key = format!("hands.{side}.arm");
        if a.urdf.as_os_str().is_empty() {
            return Err(self.fail(format!("{key}.urdf"), "\"\"", "must name a URDF file"));
        }
        for (what, link) in [("base_link", &a.base_link), ("flange_link", &a.flange_link)] {
            if link.is_empty() {
                return Err(self.fail(format!("{key}.{what}"), "\"\"", "must name a link of the arm's URDF"));
            }
        }
        self.pose(&format!("{key}.base_pose"), &a.base_pose)?;
        self.pose(&format!("{key}.mount"), &a.mount)?;
        for (i, q) in a.posture_rad.iter().enumerate() {
            self.finite(&format!("{key}.posture_rad[{i}]"), *q)?;
        }
        Ok(())
    }

    fn wire_joint(&self, key: &str, name: &str) -> Result<usize, ConfigError> {
        JOINT_NAMES.iter().position(|n| *n == name).ok_or_else(|| {
            self.fail(key, format!("{name:?}"), format!("is not a joint of the wire contract (one of {})", JOINT_NAMES.join(", ")))
        })
    }
}

impl Check<'_> {
    /// `[bridge.sah]`: rates and times positive, the two sides on different ports, each mapping's
    /// angle order a permutation with signs of +-1, the emulator's faults on real ports, fingers
    /// and calls.
    fn sah(&self, s: &crate::sah::Sah) -> Result<(), ConfigError> {
        self.in_range("bridge.sah.rate_hz", s.rate_hz, 10.0, 20_000.0)?;
        self.positive("bridge.sah.answer_timeout_ms", s.answer_timeout_ms)?;
        self.positive("bridge.sah.follow_tolerance_rad", s.follow_tolerance_rad)?;
        self.positive("bridge.sah.follow_timeout_ms", s.follow_timeout_ms)?;
        self.in_range("bridge.sah.speed_fraction", s.speed_fraction, 0.01, 1.0)?;
        if s.frozen_cycles == 0 {
            return Err(self.fail("bridge.sah.frozen_cycles", 0, "must be at least 1"));
        }
        for (side, h) in [("right", &s.right), ("left", &s.left)] {
            let key = |k: &str| format!("bridge.sah.{side}.{k}");
            if !(0..=2).contains(&h.port) {
                return Err(self.fail(key("port"), h.port, "must be 1 or 2 (the card's ports), or 0 for no hand on this side"));
            }
            let order = &h.angle_order;
            if order[0] == order[1] || order[1] == order[2] || order[0] == order[2] {
                return Err(self.fail(key("angle_order"), format!("{order:?}"), "must name abduction, flexion and pip once each"));
            }
            for (i, sign) in h.angle_sign.iter().chain([&h.thumb_sign]).enumerate() {
                if *sign != 1.0 && *sign != -1.0 {
                    let k = if i < 3 { format!("angle_sign[{i}]") } else { "thumb_sign".into() };
                    return Err(self.fail(key(&k), sign, "must be 1 or -1"));
                }
            }
            self.finite3(&key("angle_offset_rad"), &h.angle_offset_rad)?;
            self.finite(&key("thumb_offset_rad"), h.thumb_offset_rad)?;
            self.positive(&key("torque_scale"), h.torque_scale)?;
            self.positive(&key("force_scale"), h.force_scale)?;
        }
        if s.right.port != 0 && s.right.port == s.left.port {
            return Err(self.fail("bridge.sah.left.port", s.left.port, "is also bridge.sah.right.port: each hand has its own port"));
        }
        let e = &s.emulator;
        self.in_range("bridge.sah.emulator.cycle_us", e.cycle_us, 10.0, 1e5)?;
        self.positive("bridge.sah.emulator.max_speed_rad_s", e.max_speed_rad_s)?;
        self.positive("bridge.sah.emulator.grip_stiffness_nm_rad", e.grip_stiffness_nm_rad)?;
        self.positive("bridge.sah.emulator.max_torque_nm", e.max_torque_nm)?;
        self.finite("bridge.sah.emulator.temperature_c", e.temperature_c)?;
        for (side, b) in [("right_box", &e.right_box), ("left_box", &e.left_box)] {
            if let Some(b) = b {
                self.finite3(&format!("bridge.sah.emulator.{side}.center_m"), &b.center_m)?;
                self.positive3(&format!("bridge.sah.emulator.{side}.half_m"), &b.half_m)?;
            }
        }
        for (i, f) in e.faults.iter().enumerate() {
            let key = |k: &str| format!("bridge.sah.emulator.faults[{i}].{k}");
            use crate::sah::SahFaultKind as K;
            if !(1..=2).contains(&f.port) {
                return Err(self.fail(key("port"), f.port, "must be 1 or 2"));
            }
            if let Some(finger) = f.finger
                && !(0..4).contains(&finger)
            {
                return Err(self.fail(key("finger"), finger, "must be 0 (thumb), 1 (index), 2 (middle) or 3 (ring)"));
            }
            if f.kind == K::StuckFinger && f.finger.is_none() {
                return Err(self.fail(key("finger"), "(none)", "a stuck_finger fault names its finger"));
            }
            match (&f.call, f.kind) {
                (None, K::Error | K::Slow) => return Err(self.fail(key("call"), "(none)", "an error or slow fault names its call")),
                (Some(call), _) if !crate::sah::SAH_CALLS.contains(&call.as_str()) => {
                    let why = format!("is not a call of preshape_sah.h (one of {})", crate::sah::SAH_CALLS.join(", "));
                    return Err(self.fail(key("call"), format!("{call:?}"), why));
                }
                _ => {}
            }
            self.in_range(&key("after_ms"), f.after_ms, 0.0, 1e9)?;
            if f.kind == K::Slow {
                self.in_range(&key("delay_ms"), f.delay_ms, 1e-3, 1e5)?;
            }
            if f.code >= 0 && matches!(f.kind, K::Error | K::Disconnect) {
                return Err(self.fail(key("code"), f.code, "must be negative (an error code)"));
            }
        }
        Ok(())
    }
}

impl Check<'_> {
    /// Every `[planner.*]` tunable: finite and positive where it is a gain, a speed, a length or a
    /// time; fractions in (0, 1); counts at least 1.
    fn gateway(&self, g: &crate::Gateway) -> Result<(), ConfigError> {
        if let Some(k) = &g.key {
            let ok = !k.is_empty() && k.len() <= 64 && k.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
            if !ok {
                return Err(self.fail(
                    "gateway.key",
                    format!("{k:?}"),
                    "must be 1 to 64 letters, digits, '_', '-' or '.' (one Zenoh key chunk)",
                ));
            }
        }
        for (list, endpoints) in [("gateway.listen", &g.listen), ("gateway.connect", &g.connect)] {
            for (i, e) in endpoints.iter().enumerate() {
                let ok = e
                    .split_once('/')
                    .is_some_and(|(proto, addr)| matches!(proto, "tcp" | "udp") && addr.contains(':') && !addr.contains('/'));
                if !ok {
                    return Err(self.fail(
                        format!("{list}[{i}]"),
                        format!("{e:?}"),
                        "must be a Zenoh endpoint of this build's links, \"tcp/<host>:<port>\" or \"udp/<host>:<port>\"",
                    ));
                }
            }
        }
        if !g.multicast_scouting && g.connect.is_empty() && g.listen.is_empty() {
            return Err(self.fail(
                "gateway.multicast_scouting",
                false,
                "with no gateway.connect or gateway.listen endpoint, a gateway without multicast scouting can never meet another",
            ));
        }
        self.in_range("gateway.max_age_ms", g.max_age_ms, 0.1, 10_000.0)?;
        Ok(())
    }

    fn tunables(&self, p: &crate::Planner) -> Result<(), ConfigError> {
        let f = &p.field;
        for (key, v) in [
            ("k_position", f.k_position),
            ("k_orientation", f.k_orientation),
            ("k_joint", f.k_joint),
            ("k_repulsion", f.k_repulsion),
            ("max_repulsion_m_s", f.max_repulsion_m_s),
            ("influence_m", f.influence_m),
            ("target_influence_m", f.target_influence_m),
            ("tie_eps_m", f.tie_eps_m),
            ("max_base_speed_m_s", f.max_base_speed_m_s),
            ("max_base_angular_speed_rad_s", f.max_base_angular_speed_rad_s),
            ("max_joint_speed_rad_s", f.max_joint_speed_rad_s),
            ("close_to_goal_m", f.close_to_goal_m),
            ("closing_speed_m_s", f.closing_speed_m_s),
            ("safety_m", f.safety_m),
        ] {
            self.positive(&format!("planner.field.{key}"), v)?;
        }
        // inf turns the damper off.
        if f.damper_speed_m_s.is_nan() || f.damper_speed_m_s <= 0.0 {
            return Err(self.fail("planner.field.damper_speed_m_s", f.damper_speed_m_s, "must be greater than 0 (inf: no damper)"));
        }
        if f.safety_m >= f.influence_m {
            return Err(self.fail(
                "planner.field.safety_m",
                f.safety_m,
                format!("must be less than planner.field.influence_m ({})", f.influence_m),
            ));
        }
        let m = &p.motion;
        for (key, v) in [
            ("approach_back_off_m", m.approach_back_off_m),
            ("waypoint_tolerance_m", m.waypoint_tolerance_m),
            ("waypoint_tolerance_rad", m.waypoint_tolerance_rad),
            ("position_tolerance_m", m.position_tolerance_m),
            ("joint_tolerance_rad", m.joint_tolerance_rad),
            ("settled_joint_tolerance_rad", m.settled_joint_tolerance_rad),
            ("settle_window_s", m.settle_window_s),
            ("held_short_tolerance_m", m.held_short_tolerance_m),
            ("stall_window_s", m.stall_window_s),
            ("stall_floor_m", m.stall_floor_m),
            ("escape_height_m", m.escape_height_m),
        ] {
            self.positive(&format!("planner.motion.{key}"), v)?;
        }
        self.in_range("planner.motion.stall_min_progress", m.stall_min_progress, 1e-6, 1.0)?;
        let g = &p.grasp;
        self.positive("planner.grasp.clearance_m", g.clearance_m)?;
        self.positive("planner.grasp.approach_m", g.approach_m)?;
        if g.max_candidates == 0 {
            return Err(self.fail("planner.grasp.max_candidates", 0, "must be at least 1"));
        }
        let ps = &p.preshape;
        if ps.max_iterations == 0 {
            return Err(self.fail("planner.preshape.max_iterations", 0, "must be at least 1"));
        }
        for (key, v) in [
            ("tolerance_m", ps.tolerance_m),
            ("finger_spacing_m", ps.finger_spacing_m),
            ("max_step_m", ps.max_step_m),
            ("max_step_rad", ps.max_step_rad),
        ] {
            self.positive(&format!("planner.preshape.{key}"), v)?;
        }
        self.task_tunables(p)
    }

    /// The task's tunables: `[planner.search]`, `[planner.sequencer]` with its timeouts, and
    /// `[planner.sensing]`.
    fn task_tunables(&self, p: &crate::Planner) -> Result<(), ConfigError> {
        let se = &p.search;
        for (key, v) in [
            ("lift_m", se.lift_m),
            ("speed_m_s", se.speed_m_s),
            ("angular_speed_rad_s", se.angular_speed_rad_s),
            ("look_s", se.look_s),
            ("camera_distance_m", se.camera_distance_m),
        ] {
            self.positive(&format!("planner.search.{key}"), v)?;
        }
        let q = &p.sequencer;
        for (key, v) in [
            ("crush_torque_nm", q.crush_torque_nm),
            ("brace_torque_nm", q.brace_torque_nm),
            ("press_speed_m_s", q.press_speed_m_s),
            ("max_press_m", q.max_press_m),
            ("crush_feel_n", q.crush_feel_n),
            ("max_lift_rad", q.max_lift_rad),
            ("settle_s", q.settle_s),
            ("back_off_m", q.back_off_m),
            ("present_within_rad", q.present_within_rad),
            ("present_speed_rad_s", q.present_speed_rad_s),
            ("max_lead_m", q.max_lead_m),
            ("max_lead_rad", q.max_lead_rad),
            ("recovery_hold_s", q.recovery_hold_s),
            ("plan_budget_s", q.plan_budget_s),
        ] {
            self.positive(&format!("planner.sequencer.{key}"), v)?;
        }
        let sn = &p.sensing;
        for (key, v) in [
            ("touch_m", sn.touch_m),
            ("sense_radius_m", sn.sense_radius_m),
            ("press_force_n", sn.press_force_n),
            ("press_torque_nm", sn.press_torque_nm),
        ] {
            self.positive(&format!("planner.sensing.{key}"), v)?;
        }
        self.in_range("planner.sensing.box_margin_m", sn.box_margin_m, 0.0, 0.05)?;
        if sn.sense_radius_m < sn.touch_m {
            return Err(self.fail("planner.sensing.sense_radius_m", sn.sense_radius_m, "must be at least planner.sensing.touch_m"));
        }
        let t = &q.timeouts;
        for (key, v) in [
            ("grasp_s", t.grasp_s),
            ("search_s", t.search_s),
            ("regrasp_s", t.regrasp_s),
            ("release_s", t.release_s),
            ("crush_s", t.crush_s),
            ("open_s", t.open_s),
        ] {
            self.positive(&format!("planner.sequencer.timeouts.{key}"), v)?;
        }
        Ok(())
    }
}

impl Config {
    /// Checks every value; the first bad one is returned with its key path.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let c = Check { file };
        c.loop_and_hands(self)?;
        c.scene(self)?;
        c.bridge(self)?;
        c.camera(self)?;
        c.planner(self)
    }
}

impl Check<'_> {
    /// `[transport]`, `[loop]`, `[hands]` and `[limits]`.
    fn loop_and_hands(&self, cfg: &Config) -> Result<(), ConfigError> {
        let d = &cfg.transport.domain;
        let ok = !d.is_empty() && d.len() <= 64 && d.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.');
        if !ok {
            return Err(self.fail("transport.domain", format!("{d:?}"), "must be 1 to 64 letters, digits, '_', '-' or '.'"));
        }
        let rate = self.in_range("loop.rate_hz", cfg.r#loop.rate_hz, 1.0, 20_000.0)?;
        let period_ms = 1e3 / rate;
        let pt = self.positive("loop.peer_timeout_ms", cfg.r#loop.peer_timeout_ms)?;
        if pt < 3.0 * period_ms.max(100.0) {
            return Err(self.fail(
                "loop.peer_timeout_ms",
                pt,
                format!(
                    "must be at least 3 heartbeat periods ({} ms: a heartbeat every 100 ms, or every loop period when loop.rate_hz = {rate} makes that longer)",
                    3.0 * period_ms.max(100.0)
                ),
            ));
        }
        for (side, h) in cfg.hands.iter() {
            self.pose(&format!("hands.{side}.base_pose"), &h.base_pose)?;
            if h.urdf.as_os_str().is_empty() {
                return Err(self.fail(format!("hands.{side}.urdf"), "\"\"", "must name a URDF file"));
            }
            if let Some(a) = &h.arm {
                self.arm(side, a)?;
            }
        }
        self.positive("limits.joint_speed_rad_s", cfg.limits.joint_speed_rad_s)?;
        self.positive("limits.base_speed_m_s", cfg.limits.base_speed_m_s)?;
        self.positive("limits.base_angular_speed_rad_s", cfg.limits.base_angular_speed_rad_s)?;
        for (i, j) in cfg.limits.joint.iter().enumerate() {
            let key = format!("limits.joint[{i}]");
            self.wire_joint(&format!("{key}.name"), &j.name)?;
            let lo = self.finite(&format!("{key}.lower_rad"), j.lower_rad)?;
            let hi = self.finite(&format!("{key}.upper_rad"), j.upper_rad)?;
            if hi <= lo {
                return Err(self.fail(format!("{key}.upper_rad"), hi, format!("must exceed lower_rad ({lo})")));
            }
        }
        Ok(())
    }

    /// `[scene]`: the table, the box (standing wholly on the table) and the obstacles (on the table, beside the box).
    fn scene(&self, cfg: &Config) -> Result<(), ConfigError> {
        let t = &cfg.scene.table;
        self.finite3("scene.table.top_center_m", &t.top_center_m)?;
        self.positive3("scene.table.size_m", &t.size_m)?;
        let b = &cfg.scene.box_;
        self.positive3("scene.box.size_m", &b.size_m)?;
        for (i, s) in b.size_m.iter().enumerate() {
            self.in_range(&format!("scene.box.size_m[{i}]"), *s, 1e-3, 2.0)?;
        }
        self.finite3("scene.box.position_xy_m", &b.position_xy_m)?;
        self.finite("scene.box.yaw_rad", b.yaw_rad)?;
        self.in_range("scene.box.crushed_flap_rad", b.crushed_flap_rad, 0.1, 1.2)?;
        // The box stands wholly on the table: every corner of its footprint.
        if let Some((corner, k)) = off_table(footprint(b, &cfg.scene.box_pose()), t) {
            return Err(self.fail(
                "scene.box.position_xy_m",
                format!("{:?}", b.position_xy_m),
                format!(
                    "puts a corner of the box's footprint off the table, at {k} = {:.3} m (scene.table.size_m: {} m about scene.table.top_center_m: {}; scene.box.size_m, rests_on and yaw_rad count)",
                    corner[if k == "x" { 0 } else { 1 }],
                    t.size_m[if k == "x" { 0 } else { 1 }],
                    t.top_center_m[if k == "x" { 0 } else { 1 }]
                ),
            ));
        }
        for (i, o) in cfg.scene.obstacles.iter().enumerate() {
            let key = format!("scene.obstacles[{i}]");
            self.positive3(&format!("{key}.size_m"), &o.size_m)?;
            for (k, s) in o.size_m.iter().enumerate() {
                self.in_range(&format!("{key}.size_m[{k}]"), *s, 1e-3, 2.0)?;
            }
            self.finite3(&format!("{key}.position_xy_m"), &o.position_xy_m)?;
            self.finite(&format!("{key}.yaw_rad"), o.yaw_rad)?;
            let rect = (o.position_xy_m, [0.5 * o.size_m[0], 0.5 * o.size_m[1]], o.yaw_rad);
            if let Some((corner, k)) = off_table(rect, t) {
                let i = if k == "x" { 0 } else { 1 };
                return Err(self.fail(
                    format!("{key}.position_xy_m"),
                    format!("{:?}", o.position_xy_m),
                    format!(
                        "puts a corner of the obstacle's footprint off the table, at {k} = {:.3} m (scene.table.size_m: {} m about scene.table.top_center_m: {})",
                        corner[i], t.size_m[i], t.top_center_m[i]
                    ),
                ));
            }
            // Footprints on the table: the obstacle must not stand where the box stands.
            let stands = footprint(&cfg.scene.box_, &cfg.scene.box_pose());
            if rectangles_overlap((o.position_xy_m, [0.5 * o.size_m[0], 0.5 * o.size_m[1]], o.yaw_rad), stands) {
                return Err(self.fail(
                    format!("{key}.position_xy_m"),
                    format!("{:?}", o.position_xy_m),
                    "puts the obstacle where the box stands (their footprints on the table overlap)",
                ));
            }
        }
        Ok(())
    }

    /// `[bridge]` and every backend's table (and the old `[sim]`, refused).
    fn bridge(&self, cfg: &Config) -> Result<(), ConfigError> {
        if let Some(old) = &cfg.moved_sim {
            return Err(self.fail(
                "sim",
                old.to_string().trim().replace('\n', ", "),
                "the embedded simulator's settings moved to [bridge.sim] (each backend has its table under [bridge]): rename the table",
            ));
        }
        self.positive("bridge.command_timeout_ms", cfg.bridge.command_timeout_ms)?;
        let sim = &cfg.bridge.sim;
        self.positive("bridge.sim.joint_time_constant_s", sim.joint_time_constant_s)?;
        self.positive("bridge.sim.base_time_constant_s", sim.base_time_constant_s)?;
        self.positive("bridge.sim.contact_stiffness_n_m", sim.contact_stiffness_n_m)?;
        self.positive("bridge.sim.crush_force_n", sim.crush_force_n)?;
        self.open_angle("bridge.sim.open_angle_rad", sim.open_angle_rad, cfg.scene.box_.crushed_flap_rad)?;
        let n = &cfg.bridge.sensor_noise;
        for (key, v) in [
            ("torque_sd_nm", n.torque_sd_nm),
            ("torque_bias_nm", n.torque_bias_nm),
            ("force_sd_n", n.force_sd_n),
            ("force_bias_n", n.force_bias_n),
        ] {
            self.in_range(&format!("bridge.sensor_noise.{key}"), v, 0.0, 100.0)?;
        }
        let mirror = &cfg.bridge.mirror;
        self.in_range("bridge.mirror.joint_time_constant_s", mirror.joint_time_constant_s, 0.0, 10.0)?;
        self.in_range("bridge.mirror.base_time_constant_s", mirror.base_time_constant_s, 0.0, 10.0)?;
        let mj = &cfg.bridge.mujoco;
        self.in_range("bridge.mujoco.timestep_s", mj.timestep_s, 1e-5, 0.01)?;
        for (key, v) in [
            ("bridge.mujoco.joint_kp_nm_rad", mj.joint_kp_nm_rad),
            ("bridge.mujoco.joint_armature_kg_m2", mj.joint_armature_kg_m2),
            ("bridge.mujoco.joint_accel_rad_s2", mj.joint_accel_rad_s2),
            ("bridge.mujoco.base_accel_m_s2", mj.base_accel_m_s2),
            ("bridge.mujoco.base_angular_accel_rad_s2", mj.base_angular_accel_rad_s2),
            ("bridge.mujoco.base_kp_n_m", mj.base_kp_n_m),
            ("bridge.mujoco.base_kv_n_s_m", mj.base_kv_n_s_m),
            ("bridge.mujoco.base_max_force_n", mj.base_max_force_n),
            ("bridge.mujoco.base_kp_nm_rad", mj.base_kp_nm_rad),
            ("bridge.mujoco.base_kv_nm_s_rad", mj.base_kv_nm_s_rad),
            ("bridge.mujoco.base_max_torque_nm", mj.base_max_torque_nm),
            ("bridge.mujoco.box_mass_kg", mj.box_mass_kg),
            ("bridge.mujoco.friction", mj.friction),
            ("bridge.mujoco.torsional_friction_m", mj.torsional_friction_m),
            ("bridge.mujoco.impratio", mj.impratio),
            ("bridge.mujoco.crush_force_n", mj.crush_force_n),
            ("bridge.mujoco.flap_mass_kg", mj.flap_mass_kg),
        ] {
            self.positive(key, v)?;
        }
        for (key, v) in [
            ("bridge.mujoco.joint_kv_nm_s_rad", mj.joint_kv_nm_s_rad),
            ("bridge.mujoco.joint_damping_nm_s_rad", mj.joint_damping_nm_s_rad),
            ("bridge.mujoco.flap_damping_nm_s_rad", mj.flap_damping_nm_s_rad),
            ("bridge.mujoco.flap_stiffness_nm_rad", mj.flap_stiffness_nm_rad),
        ] {
            self.in_range(key, v, 0.0, 1e3)?;
        }
        self.open_angle("bridge.mujoco.open_angle_rad", mj.open_angle_rad, cfg.scene.box_.crushed_flap_rad)?;
        self.sah(&cfg.bridge.sah)?;
        Ok(())
    }

    /// `[scene.camera]`.
    fn camera(&self, cfg: &Config) -> Result<(), ConfigError> {
        let cam = &cfg.scene.camera;
        self.finite3("scene.camera.position_m", &cam.position_m)?;
        self.finite3("scene.camera.look_at_m", &cam.look_at_m)?;
        let axis: f64 = (0..3).map(|i| (cam.look_at_m[i] - cam.position_m[i]).powi(2)).sum::<f64>().sqrt();
        if axis < 1e-6 {
            return Err(self.fail("scene.camera.look_at_m", format!("{:?}", cam.look_at_m), "must differ from scene.camera.position_m"));
        }
        self.in_range("scene.camera.fov_deg", cam.fov_deg, 1.0, 179.0)?;
        self.positive("scene.camera.range_m", cam.range_m)?;
        self.in_range("scene.camera.max_incidence_deg", cam.max_incidence_deg, 1.0, 90.0)?;
        self.finite3("scene.camera.body_size_m", &cam.body_size_m)?;
        if let Some(e) = cam.body_size_m.iter().find(|&&e| !(0.0..=2.0).contains(&e)) {
            return Err(self.fail(
                "scene.camera.body_size_m",
                format!("{:?}", cam.body_size_m),
                format!("has edge {e}: each edge must be 0 to 2 m"),
            ));
        }
        let sensor = &cam.sensor;
        self.in_range("scene.camera.sensor.rate_hz", sensor.rate_hz, 0.0, 10_000.0)?;
        self.in_range("scene.camera.sensor.latency_s", sensor.latency_s, 0.0, 1.0)?;
        for (key, v, hi) in [
            ("position_sd_m", sensor.position_sd_m, 0.1),
            ("position_bias_m", sensor.position_bias_m, 0.1),
            ("angle_sd_deg", sensor.angle_sd_deg, 30.0),
            ("angle_bias_deg", sensor.angle_bias_deg, 30.0),
            ("dropout", sensor.dropout, 0.99),
            ("max_hidden", sensor.max_hidden, 1.0),
        ] {
            self.in_range(&format!("scene.camera.sensor.{key}"), v, 0.0, hi)?;
        }
        Ok(())
    }

    /// `[planner]` with its tunables and reach targets, and `[gateway]`.
    fn planner(&self, cfg: &Config) -> Result<(), ConfigError> {
        self.positive("planner.grasp_torque_nm", cfg.planner.grasp_torque_nm)?;
        if cfg.planner.procedure.as_os_str().is_empty() {
            return Err(self.fail("planner.procedure", "\"\"", "must name the task procedure's file"));
        }
        self.tunables(&cfg.planner)?;
        self.gateway(&cfg.gateway)?;
        let r = &cfg.planner.reach;
        self.positive("planner.reach.position_tolerance_m", r.position_tolerance_m)?;
        self.positive("planner.reach.joint_tolerance_rad", r.joint_tolerance_rad)?;
        for (side, t) in r.iter() {
            let Some(t) = t else { continue };
            self.pose(&format!("planner.reach.{side}.base_pose"), &t.base_pose)?;
            for (name, v) in &t.joints_rad {
                let key = format!("planner.reach.{side}.joints_rad.{name}");
                self.wire_joint(&key, name)?;
                self.finite(&key, *v)?;
            }
        }
        Ok(())
    }
}

/// Narrows `model`'s joint ranges to `[[limits.joint]]` and caps its speeds.
pub(crate) fn apply_limits(config: &Config, file: &Path, side: &str, model: &mut HandModel) -> Result<(), ConfigError> {
    let c = Check { file };
    for (i, j) in config.limits.joint.iter().enumerate() {
        let key = format!("limits.joint[{i}]");
        let w = c.wire_joint(&format!("{key}.name"), &j.name)?;
        let info = &model.joints()[w];
        if info.mimic.is_some() {
            return Err(c.fail(format!("{key}.name"), format!("{:?}", j.name), "is a coupled joint; limit its master instead"));
        }
        if j.lower_rad < info.lower_rad - 1e-9 {
            return Err(c.fail(
                format!("{key}.lower_rad"),
                j.lower_rad,
                format!("is below the {side} URDF's limit {} of {}", info.lower_rad, info.name),
            ));
        }
        if j.upper_rad > info.upper_rad + 1e-9 {
            return Err(c.fail(
                format!("{key}.upper_rad"),
                j.upper_rad,
                format!("is above the {side} URDF's limit {} of {}", info.upper_rad, info.name),
            ));
        }
        model.narrow_joint_limits(w, j.lower_rad, j.upper_rad);
    }
    model.cap_joint_speed(config.limits.joint_speed_rad_s);
    Ok(())
}

/// An arm's posture: one angle per joint of its chain, each within the URDF's range.
pub(crate) fn check_posture(file: &Path, side: &str, a: &ArmConfig, model: &ArmModel) -> Result<(), ConfigError> {
    let c = Check { file };
    let key = format!("hands.{side}.arm.posture_rad");
    if a.posture_rad.len() != model.dof() {
        return Err(c.fail(
            key,
            format!("{:?}", a.posture_rad),
            format!(
                "has {} angles; the arm's chain from {:?} to {:?} has {} joints",
                a.posture_rad.len(),
                a.base_link,
                a.flange_link,
                model.dof()
            ),
        ));
    }
    if let Some((k, q)) = model.limit_violation(&a.posture_rad, 0.0) {
        let j = &model.joints()[k];
        return Err(c.fail(
            format!("{key}[{k}]"),
            q,
            format!("is outside {}'s range [{}, {}] rad in the URDF", j.name, j.lower_rad, j.upper_rad),
        ));
    }
    Ok(())
}

/// Reach targets must lie within the (narrowed) limits and name no coupled joint.
pub(crate) fn check_reach(config: &Config, file: &Path, hands: &[HandModel; 2]) -> Result<(), ConfigError> {
    let c = Check { file };
    for ((side, t), model) in config.planner.reach.iter().into_iter().zip(hands) {
        let Some(t) = t else { continue };
        for (name, v) in &t.joints_rad {
            let key = format!("planner.reach.{side}.joints_rad.{name}");
            let w = c.wire_joint(&key, name)?;
            let info = &model.joints()[w];
            if info.mimic.is_some() {
                return Err(c.fail(key, v, "is a coupled joint; it follows its master"));
            }
            if *v < info.lower_rad || *v > info.upper_rad {
                return Err(c.fail(key, v, format!("lies outside the joint's limits [{}, {}]", info.lower_rad, info.upper_rad)));
            }
        }
    }
    Ok(())
}

/// A rectangle on the table: centre, half extents, yaw.
type Rect = ([f64; 2], [f64; 2], f64);

/// The box's footprint on the table (it stands on a face, turned by its yaw).
fn footprint(b: &crate::BoxConfig, pose: &nalgebra::Isometry3<f64>) -> Rect {
    // Half extents of the box along the world's x and y of its own turned frame: the box axes
    // that lie flat, measured along the yaw.
    let r = pose.rotation;
    let (cy, sy) = (b.yaw_rad.cos(), b.yaw_rad.sin());
    let (u, v) = (nalgebra::Vector3::new(cy, sy, 0.0), nalgebra::Vector3::new(-sy, cy, 0.0));
    let half =
        |dir: &nalgebra::Vector3<f64>| (0..3).map(|k| (r * nalgebra::Vector3::ith(k, 0.5 * b.size_m[k])).dot(dir).abs()).sum::<f64>();
    (b.position_xy_m, [half(&u), half(&v)], b.yaw_rad)
}

/// The first corner of `r` off the table top `t`, and along which axis ("x" or "y"), if any.
fn off_table(r: Rect, t: &crate::Table) -> Option<([f64; 2], &'static str)> {
    let (c, half, yaw) = r;
    let (cy, sy) = (yaw.cos(), yaw.sin());
    for (a, b) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
        let (dx, dy) = (a * half[0], b * half[1]);
        let p = [c[0] + cy * dx - sy * dy, c[1] + sy * dx + cy * dy];
        for (k, name) in [(0, "x"), (1, "y")] {
            if (p[k] - t.top_center_m[k]).abs() > 0.5 * t.size_m[k] + 1e-9 {
                return Some((p, name));
            }
        }
    }
    None
}

/// Whether two rectangles on the table overlap (separating axes).
fn rectangles_overlap(a: Rect, b: Rect) -> bool {
    let axes = |yaw: f64| [[yaw.cos(), yaw.sin()], [-yaw.sin(), yaw.cos()]];
    let (aa, ba) = (axes(a.2), axes(b.2));
    let d = [b.0[0] - a.0[0], b.0[1] - a.0[1]];
    let dot = |p: [f64; 2], q: [f64; 2]| p[0] * q[0] + p[1] * q[1];
    let radius = |axes: &[[f64; 2]; 2], half: [f64; 2], n: [f64; 2]| half[0] * dot(axes[0], n).abs() + half[1] * dot(axes[1], n).abs();
    aa.iter().chain(ba.iter()).all(|&n| dot(d, n).abs() <= radius(&aa, a.1, n) + radius(&ba, b.1, n))
}
