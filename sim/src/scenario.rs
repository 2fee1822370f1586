//! Operator scenarios as TOML files (`config/scenarios/*.toml`): the hand's
//! intent over time (relative to the handle's start), events, clutch
//! intervals, and the slave-side environment (relative to the slave tool's
//! start position). Deterministic: everything is a function of time and seed.

use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::environment::{Environment, Obstacle, Shape};
use crate::hand::HandSettings;

/// A point of the intent path: the hand's target offset from the handle's
/// start position at time `t` (master frame), linearly interpolated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub t: f64,
    pub offset: [f64; 3],
}

/// A circle in the master's x–y plane, added to the waypoints between `start` and `end`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Circle {
    /// Radius (m).
    pub radius: f64,
    /// Period of one turn (s).
    pub period: f64,
    pub start: f64,
    pub end: f64,
}

/// A sum of sines added to the waypoints from `start` (the excitation of a
/// transparency measurement): along `axis` (master frame, unit), each line
/// `[hz, amplitude (m), phase (rad)]`, eased in over its first 0.5 s.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Multisine {
    pub start: f64,
    pub axis: [f64; 3],
    pub lines: Vec<[f64; 3]>,
}

/// What happens at a time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Event {
    Release {
        t: f64,
    },
    Grasp {
        t: f64,
    },
    /// The operator stiffens or relaxes the arm (report §3.3).
    Impedance {
        t: f64,
        stiffness: f64,
        damping: f64,
    },
}

impl Event {
    pub fn time(&self) -> f64 {
        match self {
            Event::Release { t } | Event::Grasp { t } | Event::Impedance { t, .. } => *t,
        }
    }
}

/// A wall on the slave side: a plane at `distance` from the slave tool's start
/// centre along `direction`, facing the tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    pub direction: [f64; 3],
    /// Distance from the tool centre to the wall surface at start (m).
    pub distance: f64,
    /// K_E (N/m).
    pub stiffness: f64,
    #[serde(default)]
    pub damping: f64,
    #[serde(default)]
    pub friction: f64,
}

/// Where a scene body is placed from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Anchor {
    /// The slave tool's centre at start.
    #[default]
    Tool,
    /// The slave's elbow link origin at start.
    Elbow,
}

/// A body of the slave's scene (`[[scene]]`): a box to push, a table, an
/// obstacle; only the MuJoCo plant has them (every link touches them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneEntry {
    pub kind: crate::environment::SceneBodyKind,
    /// What `offset` is measured from [tool].
    #[serde(default)]
    pub from: Anchor,
    /// The body's centre from the anchor (m, base axes).
    pub offset: [f64; 3],
    /// Half extents of a box or block (m); a sphere's radius is the first.
    pub size: [f64; 3],
    /// Mass of a box (kg) [0.3].
    #[serde(default)]
    pub mass: Option<f64>,
    /// Friction coefficient [0.5].
    #[serde(default)]
    pub friction: Option<f64>,
}

/// A scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Length of the run (s).
    pub duration: f64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub hand: HandSettings,
    #[serde(default)]
    pub intent: Vec<Waypoint>,
    #[serde(default)]
    pub circle: Option<Circle>,
    #[serde(default)]
    pub multisine: Option<Multisine>,
    #[serde(default)]
    pub events: Vec<Event>,
    /// Time intervals [start, end] during which the clutch is held open.
    #[serde(default)]
    pub clutch_open: Vec<[f64; 2]>,
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// Bodies of the slave's scene for the MuJoCo plant.
    #[serde(default)]
    pub scene: Vec<SceneEntry>,
    /// A floor plane at this height (m, the slave's base frame) that every
    /// link touches, for the MuJoCo plant [none].
    #[serde(default)]
    pub floor: Option<f64>,
    /// Time window [start, end] over which transparency (felt against σ × wall
    /// force) is averaged [the last 0.5 s of the run].
    #[serde(default)]
    pub measure_window: Option<[f64; 2]>,
}

/// Why a scenario could not be had: the file, and the field and what it allows.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("{origin}: field `{field}` = {value}: {allowed}")]
    Invalid {
        origin: String,
        field: String,
        value: String,
        allowed: &'static str,
    },
}

impl Scenario {
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and checks TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.into(),
            message: e.to_string(),
        })?;
        s.validate(origin)?;
        Ok(s)
    }

    /// Checks every field's range; `origin` names the scenario in errors.
    pub fn validate(&self, origin: &str) -> Result<(), ScenarioError> {
        let bad = |field: String, value: String, allowed: &'static str| ScenarioError::Invalid {
            origin: origin.into(),
            field,
            value,
            allowed,
        };
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            return Err(bad(
                "duration".into(),
                self.duration.to_string(),
                "must be in (0, 3600] s",
            ));
        }
        let mut last = f64::NEG_INFINITY;
        for (i, w) in self.intent.iter().enumerate() {
            if !(w.t.is_finite() && w.t >= last && w.offset.iter().all(|x| x.is_finite())) {
                return Err(bad(
                    format!("intent[{i}]"),
                    format!("t {}, offset {:?}", w.t, w.offset),
                    "times must be finite and increasing, offsets finite",
                ));
            }
            last = w.t;
        }
        if let Some(m) = &self.multisine {
            let axis = Vector3::from(m.axis);
            let line_ok = |[hz, a, phi]: &[f64; 3]| {
                hz.is_finite() && *hz > 0.0 && a.is_finite() && a.abs() <= 0.1 && phi.is_finite()
            };
            if !(m.start.is_finite()
                && (axis.norm() - 1.0).abs() < 1e-6
                && m.lines.iter().all(line_ok))
            {
                return Err(bad(
                    "multisine".into(),
                    format!("start {}, axis {:?}, lines {:?}", m.start, m.axis, m.lines),
                    "start finite, axis a unit vector, each line [hz > 0, |amplitude| ≤ 0.1 m, phase] finite",
                ));
            }
        }
        for (i, w) in self.walls.iter().enumerate() {
            let n = Vector3::from(w.direction);
            if !(n.norm() > 1e-9
                && w.distance.is_finite()
                && w.stiffness > 0.0
                && w.damping >= 0.0
                && w.friction >= 0.0)
            {
                return Err(bad(
                    format!("walls[{i}]"),
                    format!(
                        "direction {:?}, distance {}, stiffness {}, damping {}, friction {}",
                        w.direction, w.distance, w.stiffness, w.damping, w.friction
                    ),
                    "direction non-zero, distance finite, stiffness > 0, damping and friction ≥ 0",
                ));
            }
        }
        if let Some(z) = self.floor {
            if !z.is_finite() {
                return Err(bad("floor".into(), format!("{z}"), "finite (m)"));
            }
        }
        for (i, b) in self.scene.iter().enumerate() {
            let size_ok = match b.kind {
                crate::environment::SceneBodyKind::Sphere => b.size[0] > 0.0,
                _ => b.size.iter().all(|x| *x > 0.0),
            };
            if !(b.offset.iter().all(|x| x.is_finite())
                && b.size.iter().all(|x| x.is_finite())
                && size_ok
                && b.mass.is_none_or(|m| m.is_finite() && m > 0.0)
                && b.friction.is_none_or(|f| f.is_finite() && f >= 0.0))
            {
                return Err(bad(
                    format!("scene[{i}]"),
                    format!(
                        "offset {:?}, size {:?}, mass {:?}, friction {:?}",
                        b.offset, b.size, b.mass, b.friction
                    ),
                    "offset finite, size > 0 (a sphere's radius first), mass > 0, friction ≥ 0",
                ));
            }
        }
        let h = &self.hand;
        for (f, v) in [
            ("hand.mass", h.mass),
            ("hand.arm_stiffness", h.arm_stiffness),
            ("hand.grip_stiffness", h.grip_stiffness),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(f.into(), v.to_string(), "must be > 0"));
            }
        }
        Ok(())
    }

    /// The phases between the hand's impedance changes: (start, end, the
    /// hand's static stiffness at the handle, N/m), the arm's K_a and the
    /// grip's K_g in series, K_a K_g / (K_a + K_g): what a handle pushed
    /// slowly against the hand feels.
    pub fn hand_stiffness_phases(&self) -> Vec<(f64, f64, f64)> {
        let series = |k_a: f64| k_a * self.hand.grip_stiffness / (k_a + self.hand.grip_stiffness);
        let mut changes: Vec<(f64, f64)> = self
            .events
            .iter()
            .filter_map(|e| match e {
                Event::Impedance { t, stiffness, .. } => Some((*t, *stiffness)),
                _ => None,
            })
            .collect();
        changes.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = Vec::new();
        let (mut start, mut k_a) = (0.0, self.hand.arm_stiffness);
        for (t, k) in changes {
            out.push((start, t, series(k_a)));
            (start, k_a) = (t, k);
        }
        out.push((start, self.duration, series(k_a)));
        out
    }

    /// The hand's intent offset at time t (master frame, from the handle's start).
    pub fn intent_offset(&self, t: f64) -> Vector3<f64> {
        let mut p = Vector3::zeros();
        if let Some(first) = self.intent.first() {
            p = Vector3::from(first.offset);
            for w in self.intent.windows(2) {
                let (a, b) = (&w[0], &w[1]);
                if t >= b.t {
                    p = Vector3::from(b.offset);
                } else if t > a.t {
                    let s = (t - a.t) / (b.t - a.t);
                    let s = s * s * (3.0 - 2.0 * s); // smoothstep: no velocity jumps
                    p = Vector3::from(a.offset) * (1.0 - s) + Vector3::from(b.offset) * s;
                    break;
                }
            }
        }
        if let Some(c) = &self.circle {
            if t > c.start {
                let tt = t.min(c.end) - c.start;
                let ramp = (tt / 0.5).min(1.0); // ease the radius in over 0.5 s
                let phase = 2.0 * std::f64::consts::PI * tt / c.period;
                p += Vector3::new(
                    c.radius * ramp * (phase.cos() - 1.0),
                    c.radius * ramp * phase.sin(),
                    0.0,
                );
            }
        }
        if let Some(m) = self.multisine.as_ref().filter(|m| t > m.start) {
            let tt = t - m.start;
            let ramp = (tt / 0.5).min(1.0);
            let x: f64 = m
                .lines
                .iter()
                .map(|[hz, a, phi]| a * (2.0 * std::f64::consts::PI * hz * tt + phi).sin())
                .sum();
            p += Vector3::from(m.axis) * (ramp * x);
        }
        p
    }

    /// Whether the clutch is held open at time t.
    pub fn clutch_open_at(&self, t: f64) -> bool {
        self.clutch_open.iter().any(|[a, b]| t >= *a && t < *b)
    }

    /// The slave-side environment with the scene's bodies, for a slave whose
    /// tool and elbow start at `tool_start` and `elbow_start` (base frame).
    pub fn environment_with_scene(
        &self,
        tool_start: &Vector3<f64>,
        elbow_start: &Vector3<f64>,
        tool_radius: f64,
    ) -> Environment {
        let mut env = self.environment(tool_start, tool_radius);
        env.bodies = self
            .scene
            .iter()
            .map(|b| {
                let anchor = match b.from {
                    Anchor::Tool => tool_start,
                    Anchor::Elbow => elbow_start,
                };
                crate::environment::SceneBody {
                    kind: b.kind,
                    center: (anchor + Vector3::from(b.offset)).into(),
                    size: b.size,
                    mass: b.mass.unwrap_or(0.3),
                    friction: b.friction.unwrap_or(0.5),
                }
            })
            .collect();
        env
    }

    /// The slave-side environment for a slave tool starting at `tool_start` (base frame).
    pub fn environment(&self, tool_start: &Vector3<f64>, tool_radius: f64) -> Environment {
        Environment::new(
            self.walls
                .iter()
                .map(|w| {
                    let n = Vector3::from(w.direction).normalize();
                    let point = tool_start + n * (w.distance + tool_radius);
                    Obstacle {
                        shape: Shape::Plane {
                            point: point.into(),
                            normal: (-n).into(),
                        },
                        stiffness: w.stiffness,
                        damping: w.damping,
                        friction: w.friction,
                    }
                })
                .collect(),
        )
    }
}
