//! The vehicle as the local planner sees it: a kinematic bicycle (rear-axle reference point,
//! wheelbase, steering limit) with a rectangular footprint.
//!
//! A pose `(x, y, heading)` is the centre of the rear axle in the map frame, heading counter-
//! clockwise from +x. The footprint is the rectangle `length x width` that reaches
//! `rear_overhang` behind the rear axle and `length - rear_overhang` ahead of it, centred
//! sideways on the axle.

use crate::error::{Error, Result};

/// Geometry and steering limit of the vehicle.
///
/// The defaults describe a two-seat side-by-side like the paper's Polaris RZR: 2.95 m x 1.60 m
/// overall, wheelbase 2.10 m, the rear axle 0.42 m from the rear (half the overhang the
/// wheelbase leaves), and a 0.5 rad (28.6 degree) steering limit, so the rear axle turns on a
/// circle of at least `2.10 / tan(0.5)` = 3.84 m. These are round figures chosen to fit that
/// class of vehicle, not one model's data sheet: measure your own vehicle and set them. The
/// `Default` impl is the one place they are set: Python's `VehicleParams()` and the simulator's
/// bicycle read theirs from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// Distance from the rear axle to the front axle, metres.
    pub wheelbase: f64,
    /// Largest front-wheel steering angle each way, radians, in (0, pi/2).
    pub max_steer: f64,
    /// Footprint length, metres (bumper to bumper).
    pub length: f64,
    /// Footprint width, metres.
    pub width: f64,
    /// Distance from the rear of the footprint to the rear axle, metres, in [0, length].
    pub rear_overhang: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            wheelbase: 2.10,
            max_steer: 0.5,
            length: 2.95,
            width: 1.60,
            rear_overhang: 0.42,
        }
    }
}

/// The largest vehicle dimension accepted, metres (a sanity bound, not a physical one).
pub const MAX_DIMENSION: f64 = 1e3;

impl VehicleParams {
    /// Checks every field, naming the first one out of range.
    pub fn validate(&self) -> Result<()> {
        let positive = |arg: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= MAX_DIMENSION {
                Ok(())
            } else {
                Err(Error::invalid(
                    arg,
                    format!("a finite length in metres in (0, {MAX_DIMENSION}]"),
                    v,
                ))
            }
        };
        positive("wheelbase", self.wheelbase)?;
        positive("length", self.length)?;
        positive("width", self.width)?;
        if !(self.max_steer.is_finite()
            && self.max_steer > 1e-3
            && self.max_steer < std::f64::consts::FRAC_PI_2 - 1e-3)
        {
            return Err(Error::invalid(
                "max_steer",
                "an angle in radians in (0.001, pi/2 - 0.001)",
                self.max_steer,
            ));
        }
        if !(self.rear_overhang.is_finite()
            && self.rear_overhang >= 0.0
            && self.rear_overhang <= self.length)
        {
            return Err(Error::invalid(
                "rear_overhang",
                format!("metres in [0, length = {}]", self.length),
                self.rear_overhang,
            ));
        }
        Ok(())
    }

    /// Smallest radius the rear axle can turn on, `wheelbase / tan(max_steer)`, metres.
    pub fn min_turning_radius(&self) -> f64 {
        self.wheelbase / self.max_steer.tan()
    }

    /// Largest path curvature, `1 / min_turning_radius`, 1/metres.
    pub fn max_curvature(&self) -> f64 {
        self.max_steer.tan() / self.wheelbase
    }

    /// Curvature of the rear axle's path at steering angle `steer` (radians).
    pub fn curvature(&self, steer: f64) -> f64 {
        steer.tan() / self.wheelbase
    }

    /// Distance from the rear axle forward to the front of the footprint.
    pub fn front_extent(&self) -> f64 {
        self.length - self.rear_overhang
    }

    /// Offset of the footprint's centre ahead of the rear axle, metres.
    pub fn center_offset(&self) -> f64 {
        0.5 * self.length - self.rear_overhang
    }

    /// Distance from the rear axle to the farthest footprint corner, metres.
    pub fn max_reach(&self) -> f64 {
        let ahead = self.front_extent().max(self.rear_overhang);
        ahead.hypot(0.5 * self.width)
    }

    /// The footprint's corners at `pose`, grown by `margin` metres on every side, counter-
    /// clockwise from rear right.
    pub fn corners(&self, pose: [f64; 3], margin: f64) -> [[f64; 2]; 4] {
        let (s, c) = pose[2].sin_cos();
        let back = -self.rear_overhang - margin;
        let front = self.front_extent() + margin;
        let half = 0.5 * self.width + margin;
        let at = |u: f64, v: f64| [pose[0] + c * u - s * v, pose[1] + s * u + c * v];
        [
            at(back, -half),
            at(front, -half),
            at(front, half),
            at(back, half),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_turn_on_3_84_m() {
        let v = VehicleParams::default();
        v.validate().unwrap();
        assert!((v.min_turning_radius() - 3.844).abs() < 1e-3);
        assert!((v.max_curvature() * v.min_turning_radius() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_fields_are_named() {
        let bad = [
            (
                VehicleParams {
                    wheelbase: 0.0,
                    ..Default::default()
                },
                "wheelbase",
            ),
            (
                VehicleParams {
                    length: f64::NAN,
                    ..Default::default()
                },
                "length",
            ),
            (
                VehicleParams {
                    width: -1.0,
                    ..Default::default()
                },
                "width",
            ),
            (
                VehicleParams {
                    max_steer: 1.6,
                    ..Default::default()
                },
                "max_steer",
            ),
            (
                VehicleParams {
                    rear_overhang: 3.0,
                    ..Default::default()
                },
                "rear_overhang",
            ),
        ];
        for (v, name) in bad {
            match v.validate() {
                Err(Error::InvalidArgument { arg, .. }) => assert_eq!(arg, name),
                other => panic!("{name}: {other:?}"),
            }
        }
    }

    #[test]
    fn corners_at_the_origin() {
        let v = VehicleParams::default();
        let c = v.corners([0.0, 0.0, 0.0], 0.0);
        assert_eq!(c[0], [-0.42, -0.8]);
        assert!((c[2][0] - 2.53).abs() < 1e-12 && (c[2][1] - 0.8).abs() < 1e-12);
    }
}
