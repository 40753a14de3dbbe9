//! The embedded simulator's contacts: links against the table, the obstacles, the box and the
//! other hand; the hands' steps undone where they would press deeper into something rigid; the
//! torque limits; which hand holds the box.

use super::*;

impl Sim {
    /// Deepest penetration of a cuboid `shape` at `pose` (bounding radius `radius`) into the table
    /// or an obstacle (0 when none).
    pub(super) fn fixed_penetration(&self, shape: &Cuboid, pose: &Isometry3<f64>, radius: f64) -> f64 {
        let p = to_pose(pose);
        let depth =
            |other: &Cuboid, at: &Isometry3<f64>| cuboid_contact(&p, shape, &to_pose(at), other, 0.0).map_or(0.0, |c| (-c.dist).max(0.0));
        self.obstacles
            .iter()
            .filter(|(_, at, r)| (at.translation.vector - pose.translation.vector).norm() <= radius + r)
            .fold(depth(&self.table, &self.table_pose), |worst, (other, at, _)| worst.max(depth(other, at)))
    }

    /// Deepest penetration of any link of hand `h` (as it is now) into the table or an obstacle (0
    /// when none).
    pub(super) fn table_penetration(&self, h: usize) -> f64 {
        let s = &self.hands[h].shapes;
        (0..s.links.len())
            .map(|k| self.fixed_penetration(&s.cuboids[k], &s.poses[k], s.cuboids[k].half_extents.length()))
            .fold(0.0, f64::max)
    }

    /// Deepest penetration of the box at `pose` into the table or an obstacle (0 when none).
    pub(super) fn box_penetration(&self, pose: &Isometry3<f64>) -> f64 {
        self.fixed_penetration(&self.box_shape, pose, 0.5 * self.box_size.norm())
    }

    pub(super) fn step_hand(&mut self, h: usize, dt: f64) {
        let pen_before = self.table_penetration(h);
        let hand = &mut self.hands[h];
        let (q_prev, base_prev) = (hand.q, hand.base);
        let arm_prev = hand.arm.as_ref().map(|a| *a.q());
        let (q_des, base_des) = match hand.mode {
            CommandMode::Hold => (hand.q, hand.base),
            CommandMode::Position => (hand.q_cmd, hand.base_cmd),
        };
        lag_joints_toward(&hand.model, &mut hand.q, &q_des, self.joint_tau, dt);
        hand.base = match &mut hand.arm {
            Some(arm) => arm.step(dt),
            None => lag_pose_toward(&hand.base, &base_des, self.base_tau, self.base_speed, self.base_ang_speed, dt).0,
        };
        hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
        hand.shapes.update(&hand.model, &hand.frames);
        let mut pen = self.table_penetration(h);
        if pen > TABLE_TOLERANCE && pen > pen_before {
            // The table and the obstacles are rigid: a step that presses a link deeper than the
            // tolerance is undone, the joints' first (fingers closing onto an obstacle), then the
            // base's. A step that leaves an obstacle a link is in is not undone.
            let hand = &mut self.hands[h];
            hand.q = q_prev;
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
            pen = self.table_penetration(h);
        }
        // The box this hand carries is rigid against the table and the obstacles too: a base step
        // that would press it deeper into one is undone.
        let carried = match self.held {
            Some((holder, rel)) if holder == h => {
                let pen_after = self.box_penetration(&(self.hands[h].base * rel));
                pen_after > TABLE_TOLERANCE && pen_after > self.box_penetration(&self.box_pose)
            }
            _ => false,
        };
        let hand = &mut self.hands[h];
        if (pen > TABLE_TOLERANCE && pen > pen_before) || carried {
            hand.base = base_prev;
            if let (Some(arm), Some(q)) = (&mut hand.arm, &arm_prev) {
                arm.restore(q);
            }
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
        for ((v, q), p) in hand.qd.iter_mut().zip(&hand.q).zip(&q_prev) {
            *v = (q - p) / dt;
        }
        hand.base_lin = (hand.base.translation.vector - base_prev.translation.vector) / dt;
        hand.base_ang = (hand.base.rotation * base_prev.rotation.inverse()).scaled_axis() / dt;
    }

    /// Contacts of hand `h` with the box and the table; contact torques and contact bits.
    pub(super) fn contacts(&mut self, h: usize) {
        let bp = to_pose(&self.box_pose);
        let tp = to_pose(&self.table_pose);
        let top = self.top_of_table();
        let stiffness = self.stiffness;
        let jac = &mut self.jac_scratch;
        let to_box = self.box_pose.inverse();
        let opening = self.opening_area;
        let opening_force = &mut self.opening_force;
        let hand = &mut self.hands[h];
        hand.torque = [0.0; NQ];
        hand.tip_force = [Vector3::zeros(); FINGERS];
        hand.contact_groups = 0;
        for k in 0..hand.shapes.links.len() {
            let (pose, shape) = (&hand.shapes.parry_poses[k], &hand.shapes.cuboids[k]);
            let box_c = cuboid_contact(pose, shape, &bp, &self.box_shape, CONTACT_MARGIN);
            // Only links near the table's top need the table query; the nearest obstacle within
            // reach counts like the table.
            let mut table_c = if hand.shapes.poses[k].translation.vector.z - top < 0.1 {
                cuboid_contact(pose, shape, &tp, &self.table, CONTACT_MARGIN)
            } else {
                None
            };
            let r = shape.half_extents.length();
            for (o_shape, o_pose, radius) in &self.obstacles {
                if (hand.shapes.poses[k].translation.vector - o_pose.translation.vector).norm() > r + radius + CONTACT_MARGIN {
                    continue;
                }
                if let Some(c) = cuboid_contact(pose, shape, &to_pose(o_pose), o_shape, CONTACT_MARGIN)
                    && table_c.is_none_or(|t| c.dist < t.dist)
                {
                    table_c = Some(c);
                }
            }
            let link = hand.shapes.links[k];
            let group = hand.shapes.groups[k];
            hand.box_contacts[k] = None;
            for (is_box, c) in [(true, box_c), (false, table_c)] {
                let Some(c) = c else { continue };
                let n = from_vector(c.normal1);
                let p = from_point(c.point1);
                let depth = (-c.dist).max(0.0);
                if depth > 0.0 {
                    if is_box {
                        let on_box = to_box * from_point(c.point2);
                        if opening.contains(&[on_box.x, on_box.y, on_box.z], 3e-3) {
                            *opening_force += stiffness * depth;
                        }
                    }
                    // Force on the link: pushed back along -n.
                    let f = -n * (stiffness * depth);
                    if let Some(finger) = hand.sensor_of[k] {
                        hand.tip_force[finger] += f;
                    }
                    hand.model.point_jacobian(&hand.frames, link, &p, jac);
                    for i in 0..NQ {
                        hand.torque[i] += jac.fixed_view::<3, 1>(0, 6 + i).dot(&f);
                    }
                }
                if is_box {
                    hand.box_contacts[k] = Some(LinkContact { dist: c.dist, normal: n });
                }
                hand.contact_groups |= 1 << group.index();
            }
        }
    }

    /// Contacts between the two hands' links (reported only).
    pub(super) fn hand_hand_contacts(&mut self) {
        let (r, l) = self.hands.split_at_mut(1);
        let (a, b) = (&mut r[0], &mut l[0]);
        if (a.base.translation.vector - b.base.translation.vector).norm() > 0.8 {
            return;
        }
        for i in 0..a.shapes.links.len() {
            let ri = a.shapes.cuboids[i].half_extents.length();
            for j in 0..b.shapes.links.len() {
                let rj = b.shapes.cuboids[j].half_extents.length();
                let d = (a.shapes.poses[i].translation.vector - b.shapes.poses[j].translation.vector).norm();
                if d > ri + rj + CONTACT_MARGIN {
                    continue;
                }
                if cuboid_contact(
                    &a.shapes.parry_poses[i],
                    &a.shapes.cuboids[i],
                    &b.shapes.parry_poses[j],
                    &b.shapes.cuboids[j],
                    CONTACT_MARGIN,
                )
                .is_some()
                {
                    a.contact_groups |= 1 << a.shapes.groups[i].index();
                    b.contact_groups |= 1 << b.shapes.groups[j].index();
                }
            }
        }
    }

    /// Whether hand `h` holds the box: its thumb and its palm or fingers touch it from opposing
    /// sides.
    pub(super) fn holds(&self, h: usize) -> bool {
        let hand = &self.hands[h];
        let mut thumb = Vector3::zeros();
        let mut other = Vector3::zeros();
        for (k, c) in hand.box_contacts.iter().enumerate() {
            let Some(c) = c else { continue };
            if c.dist > CONTACT_MARGIN {
                continue;
            }
            match hand.shapes.groups[k] {
                Group::Thumb => thumb += c.normal,
                Group::Fingers | Group::Palm => other += c.normal,
            }
        }
        let (tn, on) = (thumb.norm(), other.norm());
        tn > 0.0 && on > 0.0 && thumb.dot(&other) / (tn * on) < -0.5
    }

    /// Torque limit: a joint whose contact torque exceeds its limit returns to where it was.
    pub(super) fn enforce_torque_limits(&mut self, h: usize, q_before: &[f64; NQ]) {
        let hand = &mut self.hands[h];
        let mut changed = false;
        for &i in hand.model.actuated() {
            let limit = if hand.max_torque_nm > 0.0 { hand.max_torque_nm } else { hand.model.joints()[i].max_effort_nm };
            let tau = hand.model.coupled_torque(&hand.torque, i);
            // Only motion that increases the pressing torque is stopped.
            let moving_into = (hand.q[i] - q_before[i]) * -tau > 0.0;
            if tau.abs() > limit && moving_into {
                hand.q[i] = q_before[i];
                changed = true;
            }
        }
        if changed {
            hand.model.apply_coupling(&mut hand.q);
            hand.model.forward(&hand.base, &hand.q, &mut hand.frames);
            hand.shapes.update(&hand.model, &hand.frames);
        }
    }
}
