//! How the embedded simulator's box moves: carried by the hand that holds it, pushed by links
//! that press into it, set down on the table; and its opening area, crushed and lifted.

use super::*;

impl Sim {
    /// Advances the opening area: crushed by enough force, opened by the thumb dragging its flap.
    pub(super) fn step_opening(&mut self) {
        match self.opening {
            Opening::Intact if self.opening_force >= self.crush_force => self.opening = Opening::Crushed,
            Opening::Crushed => {
                let to_box = self.box_pose.inverse();
                for hand in &self.hands {
                    let tip = (to_box * hand.model.fingertip(&hand.frames, Finger::Thumb)).coords;
                    let tip = [tip.x, tip.y, tip.z];
                    if self.flap.under(&self.opening_area, &tip, self.flap_angle, FLAP_GRIP) {
                        self.flap_angle = self.flap_angle.max(self.flap.angle_of(&self.opening_area, &tip));
                    }
                }
                if self.flap_angle >= self.open_angle {
                    self.opening = Opening::Open;
                }
            }
            _ => {}
        }
    }

    /// Turns the box onto the face nearest to down (a box set down tilted does not rest on an
    /// edge: it tips onto a face).
    pub(super) fn settle_flat(&mut self) {
        let r = self.box_pose.rotation;
        let down = -Vector3::z();
        let normal = (0..6)
            .map(|i| r * Vector3::ith(i / 2, if i % 2 == 0 { 1.0 } else { -1.0 }))
            .max_by(|a, b| a.dot(&down).total_cmp(&b.dot(&down)))
            .unwrap_or(down);
        if normal.dot(&down) < 1.0 - 1e-12
            && let Some(settle) = nalgebra::UnitQuaternion::rotation_between(&normal, &down)
        {
            self.box_pose.rotation = settle * r;
        }
    }

    pub(super) fn top_of_table(&self) -> f64 {
        self.table_pose.translation.vector.z + self.table.half_extents.z
    }

    pub(super) fn step_box(&mut self, dt: f64) {
        let prev = self.box_pose;
        let holding: [bool; HANDS] = [self.holds(0), self.holds(1)];
        self.held = match self.held {
            Some((h, rel)) if holding[h] => Some((h, rel)),
            _ => (0..HANDS).find(|&h| holding[h]).map(|h| (h, self.hands[h].base.inverse() * self.box_pose)),
        };
        if let Some((h, rel)) = self.held {
            self.box_pose = self.hands[h].base * rel;
            let lowest = self.lowest_corner_z();
            self.on_table = lowest <= self.top_of_table() + CONTACT_MARGIN;
        } else {
            // Pushed out of penetrating links (horizontally while on the table), unless links
            // press from opposing sides: then it is squeezed and stays (static friction, quasi-
            // static). Shallow contacts do not overcome friction.
            let mut push = Vector3::<f64>::zeros();
            let mut first: Option<Vector3<f64>> = None;
            let mut opposed = false;
            for hand in &self.hands {
                for c in hand.box_contacts.iter().flatten() {
                    if c.dist < -PUSH_DEPTH {
                        let mut d = c.normal * (-c.dist - PUSH_DEPTH);
                        if self.on_table {
                            d.z = 0.0;
                        }
                        match first {
                            None => first = Some(d),
                            Some(f) if f.dot(&d) < 0.0 => opposed = true,
                            Some(_) => {}
                        }
                        for k in 0..3 {
                            if d[k].abs() > push[k].abs() {
                                push[k] = d[k];
                            }
                        }
                    }
                }
            }
            if opposed {
                push = Vector3::zeros();
            }
            self.box_pose.translation.vector += push;
            // Set down on the table when released above it, on a face.
            self.settle_flat();
            let lowest = self.lowest_corner_z();
            let top = self.top_of_table();
            self.box_pose.translation.vector.z += top - lowest;
            self.on_table = true;
        }
        self.box_lin = (self.box_pose.translation.vector - prev.translation.vector) / dt;
        self.box_ang = (self.box_pose.rotation * prev.rotation.inverse()).scaled_axis() / dt;
    }

    pub(super) fn lowest_corner_z(&self) -> f64 {
        lowest_z(&self.box_pose, &(self.box_size * 0.5))
    }
}
