//! How the planner's estimate compared with the simulator's truth, tick by tick.

/// How the planner's estimate ([`preshape_planner::sensing::Estimate`]) compared with a
/// simulator's truth (`held_by`, `contact_groups`, `on_table`, the opening's state), tick by tick.
#[derive(Debug, Clone, Default)]
pub struct Agreement {
    pub ticks: u64,
    /// Ticks on which everything agreed.
    pub agreed: u64,
    /// Ticks on which each quantity agreed, in [`Agreement::QUANTITIES`] order.
    pub each: [u64; 4],
    /// Ticks on which the camera saw the opening area, and of those the ones on which the
    /// opening's state agreed (the estimate keeps the last state seen while the area is hidden,
    /// by design: the camera alone judges it).
    pub seen: u64,
    pub seen_agreed: u64,
    /// The longest run of consecutive ticks on which one quantity disagreed: its length, s, what
    /// disagreed (estimate against truth) and when it began, s.
    pub worst: Option<(f64, String, f64)>,
    /// Per quantity, when its current run of disagreement began and what it was.
    open: [Option<(f64, String)>; 4],
}

impl Agreement {
    /// What is compared: who holds the box (each hand the truth says holds it is estimated to,
    /// none when the truth says none: during a hand-over both may hold), each hand's contact
    /// groups, whether the box rests on the table, the opening's state.
    pub const QUANTITIES: [&'static str; 4] = ["holds", "contacts", "on table", "opening"];

    /// Compares one tick's estimate with the truth in `f`, at time `t`.
    pub fn record(&mut self, est: &preshape_planner::sensing::Estimate, f: &preshape_bridge::StateFrame, t: f64) {
        let held = f.objects.held_by;
        let holds_ok = match held {
            h @ 0..=1 => est.hands[h as usize].holds,
            _ => !est.hands.iter().any(|e| e.holds),
        };
        let contacts_ok = (0..2).all(|h| est.hands[h].touching == f.joints.hands[h].contact_groups);
        let table_ok = est.on_table == (f.objects.on_table == 1);
        let opening_ok = est.opening_state == f.objects.opening_state;
        let ok = [holds_ok, contacts_ok, table_ok, opening_ok];
        if f.objects.camera.opening_visible == 1 {
            self.seen += 1;
            self.seen_agreed += u64::from(opening_ok);
        }
        self.ticks += 1;
        self.agreed += u64::from(ok.iter().all(|&o| o));
        for (q, &good) in ok.iter().enumerate() {
            self.each[q] += u64::from(good);
            if good {
                self.close(q, t);
            } else if self.open[q].is_none() {
                let what = match q {
                    0 => format!("holds: estimate R {} L {}, truth held_by {held}", est.hands[0].holds, est.hands[1].holds),
                    1 => format!(
                        "contacts: estimate R {:#05b} L {:#05b}, truth R {:#05b} L {:#05b}",
                        est.hands[0].touching, est.hands[1].touching, f.joints.hands[0].contact_groups, f.joints.hands[1].contact_groups
                    ),
                    2 => format!("on table: estimate {}, truth {}", est.on_table, f.objects.on_table),
                    _ => format!("opening: estimate {}, truth {}", est.opening_state, f.objects.opening_state),
                };
                self.open[q] = Some((t, what));
            }
        }
    }

    fn close(&mut self, q: usize, t: f64) {
        if let Some((from, what)) = self.open[q].take()
            && self.worst.as_ref().is_none_or(|(len, _, _)| t - from > *len)
        {
            self.worst = Some((t - from, what, from));
        }
    }

    /// Ends the open runs at time `t`.
    pub fn finish(&mut self, t: f64) {
        for q in 0..4 {
            self.close(q, t);
        }
    }
}

/// How far the planner's box estimate ([`preshape_planner::task::recovery::Task::box_estimate`])
/// was from the simulator's box, tick by tick: position (um) and angle (urad) while a hand held
/// the box and while it rested on the table, and the ticks on which the planner had no estimate.
#[derive(Debug, Clone)]
pub struct BoxError {
    /// Position and angle errors while held, then while resting.
    pub held: [hdrhistogram::Histogram<u64>; 2],
    pub resting: [hdrhistogram::Histogram<u64>; 2],
    pub unknown: u64,
    pub ticks: u64,
}

impl Default for BoxError {
    fn default() -> Self {
        let h = || hdrhistogram::Histogram::new_with_bounds(1, 10_000_000, 3).expect("histogram bounds");
        Self { held: [h(), h()], resting: [h(), h()], unknown: 0, ticks: 0 }
    }
}

impl BoxError {
    /// One tick: the planner's estimate against the truth in `f`.
    pub fn record(&mut self, estimate: Option<nalgebra::Isometry3<f64>>, f: &preshape_bridge::StateFrame) {
        let Some(truth) = preshape_model::wire::iso_from_pose(&f.objects.box_pose) else { return };
        self.ticks += 1;
        let Some(e) = estimate else {
            self.unknown += 1;
            return;
        };
        let into = if f.objects.held_by >= 0 {
            &mut self.held
        } else if f.objects.on_table == 1 {
            &mut self.resting
        } else {
            return;
        };
        let dp = (e.translation.vector - truth.translation.vector).norm();
        let da = e.rotation.angle_to(&truth.rotation);
        into[0].saturating_record((dp * 1e6).round() as u64);
        into[1].saturating_record((da * 1e6).round() as u64);
    }

    /// Adds `other`'s ticks.
    pub fn add(&mut self, other: &Self) {
        for (a, b) in self.held.iter_mut().chain(self.resting.iter_mut()).zip(other.held.iter().chain(other.resting.iter())) {
            let _ = a.add(b);
        }
        self.unknown += other.unknown;
        self.ticks += other.ticks;
    }

    /// `held: p50 1.2 mm 0.3 deg, p99 4.0 mm 1.1 deg; resting: ...; unknown on 0.1% of ticks`.
    pub fn line(&self) -> String {
        let part = |name: &str, h: &[hdrhistogram::Histogram<u64>; 2]| {
            let at = |q: f64| (h[0].value_at_quantile(q) as f64 * 1e-3, (h[1].value_at_quantile(q) as f64 * 1e-6).to_degrees());
            let ((p50, a50), (p99, a99)) = (at(0.5), at(0.99));
            format!("{name} ({} ticks): p50 {p50:.1} mm {a50:.2} deg, p99 {p99:.1} mm {a99:.2} deg", h[0].len())
        };
        format!(
            "{}; {}; no estimate on {:.2}% of ticks",
            part("held", &self.held),
            part("on the table", &self.resting),
            100.0 * self.unknown as f64 / self.ticks.max(1) as f64
        )
    }
}
