//! The encounter model's parameters (`config/model.toml`), their validation and their
//! fingerprint.
//!
//! Defaults are the paper's values (§3, §4.1); where the paper is silent the choice is
//! explained in `docs/model.md`. A policy file stores these parameters and their
//! fingerprint, so a policy can be checked against the model it is meant to fly.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, Source};
use crate::sim::scenario::Scenario;

/// How the intruder chooses its turn each step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntruderBehaviour {
    /// Left, straight or right with probability 1/3 each (the paper's model).
    Random,
    /// Never turns.
    Straight,
    /// Always turns the same way (chosen at random per encounter): flies a circle.
    Circling,
    /// Turns towards own aircraft (pure pursuit).
    Intercepting,
    /// Turns towards own aircraft and climbs or descends towards its altitude (pure
    /// pursuit in 3-D; 3-D models only): at up to the fastest of
    /// `vertical.intruder_vertical_rate_mps` in the model, the scenario's rate in the
    /// simulator.
    Pursuing,
}

impl IntruderBehaviour {
    /// The name in model files.
    pub fn name(self) -> &'static str {
        match self {
            IntruderBehaviour::Random => "random",
            IntruderBehaviour::Straight => "straight",
            IntruderBehaviour::Circling => "circling",
            IntruderBehaviour::Intercepting => "intercepting",
            IntruderBehaviour::Pursuing => "pursuing",
        }
    }
}

/// Eq. (6) with the experiments' step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Dynamics {
    /// ω_m·Δt_h: heading change of one bank action (π/6).
    pub bank_angle_rad: f64,
    /// u: the common horizontal speed of both aircraft.
    pub speed_mps: f64,
    /// Δt_f: time flown straight after banking (u·Δt_f = 1 m).
    pub flight_time_s: f64,
    /// Time between two observations/decisions (the sensor reports once per second).
    pub decision_period_s: f64,
}

/// Which observation model the policy sees (`crate::encounter::sensor`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObservationKind {
    /// The paper's eqs. (7)–(9): L, R or N.
    #[default]
    Lrn,
    /// What ADS-B tells: bearing sector × range bin × closing/opening, all around.
    Informed,
}

impl ObservationKind {
    pub fn is_lrn(&self) -> bool {
        *self == ObservationKind::Lrn
    }

    /// The name the model file uses.
    pub fn name(self) -> &'static str {
        match self {
            ObservationKind::Lrn => "lrn",
            ObservationKind::Informed => "informed",
        }
    }
}

/// Bearing sectors of an informed sensor unless the model file says otherwise.
pub const DEFAULT_SECTORS: u32 = 8;
/// Inner range-bin edges of an informed sensor unless the model file says otherwise, m.
pub const DEFAULT_BIN_EDGES_M: [f64; 2] = [5.0, 10.0];

/// Eqs. (7)–(9), or the informed sensor. The informed keys are written (and fingerprinted)
/// only when set, so the paper's model keeps the fingerprint it always had.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Sensor {
    /// r: the intruder is seen when within this distance (and, L/R/N, not behind).
    pub detection_range_m: f64,
    /// `"lrn"` (the paper's) or `"informed"`.
    #[serde(skip_serializing_if = "ObservationKind::is_lrn")]
    pub observations: ObservationKind,
    /// Informed: how many bearing sectors divide the full circle (sector 0 starts dead ahead,
    /// counting clockwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bearing_sectors: Option<u32>,
    /// Informed: the inner edges of the range bins, ascending, below the detection range.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub range_bins_m: Option<Vec<f64>>,
    /// Informed: the reported position's error, 1σ per axis (ADS-B's NACp), m. The model
    /// draws a fresh error each decision.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_sigma_m: Option<f64>,
    /// Informed, 3-D models only: the inner edges of the relative-altitude bins (the
    /// intruder's altitude above own at their horizontal closest approach, m, ascending),
    /// e.g. `[-2, 2]` for below, level and above. Unset: altitude is not observed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub altitude_bins_m: Option<Vec<f64>>,
    /// Informed, 3-D models only: the inner edges of the vertical-rate bins (the intruder's
    /// reported vertical rate, up positive, m/s, ascending), e.g. `[-0.25, 0.25]` for
    /// descending, level and climbing. Unset: the rate is not observed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vertical_rate_bins_mps: Option<Vec<f64>>,
    /// Informed: an intruder reads "closing" only while its range tau (range over closing
    /// speed, TCAS's τ) is at most this, s; one closing too slowly to arrive within it reads
    /// "opening". Unset: closing whenever the range shrinks.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closing_within_s: Option<f64>,
    /// Informed, with `closing_within_s`: TCAS's DMOD, m. The tau becomes TCAS's modified
    /// tau (r² − DMOD²) / (−r·ṙ), so that within this range every closing intruder reads
    /// "closing", however slowly it closes. Unset: 0, the plain range tau.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub closing_dmod_m: Option<f64>,
}

impl Sensor {
    /// The informed sensor's bearing sectors.
    pub fn sectors(&self) -> u32 {
        self.bearing_sectors.unwrap_or(DEFAULT_SECTORS)
    }

    /// The informed sensor's inner range-bin edges.
    pub fn bin_edges_m(&self) -> &[f64] {
        self.range_bins_m.as_deref().unwrap_or(&DEFAULT_BIN_EDGES_M)
    }

    /// The inner edges of the relative-altitude bins (none: altitude is not observed).
    pub fn altitude_edges_m(&self) -> &[f64] {
        self.altitude_bins_m.as_deref().unwrap_or(&[])
    }

    /// The inner edges of the vertical-rate bins (none: the rate is not observed).
    pub fn rate_edges_mps(&self) -> &[f64] {
        self.vertical_rate_bins_mps.as_deref().unwrap_or(&[])
    }

    /// The longest range tau that still reads "closing", s (infinite when unset).
    pub fn closing_within_s(&self) -> f64 {
        self.closing_within_s.unwrap_or(f64::INFINITY)
    }

    /// TCAS's DMOD of the closing test, m (0 when unset).
    pub fn closing_dmod_m(&self) -> f64 {
        self.closing_dmod_m.unwrap_or(0.0)
    }

    /// The reported position's error (0 for the paper's sensor).
    pub fn position_sigma_m(&self) -> f64 {
        self.position_sigma_m.unwrap_or(0.0)
    }

    /// Writes the informed sensor's defaults out, so that a policy file records (and its
    /// fingerprint covers) every value its sensor used.
    pub fn with_explicit_defaults(mut self) -> Sensor {
        if !self.observations.is_lrn() {
            self.bearing_sectors = Some(self.sectors());
            self.range_bins_m = Some(self.bin_edges_m().to_vec());
            self.position_sigma_m = Some(self.position_sigma_m());
        }
        self
    }

    fn validate(&self) -> Result<(), Invalid> {
        let range = self.detection_range_m;
        positive("sensor", "detection_range_m", range)?;
        if self.observations.is_lrn() {
            let informed_only = [
                ("bearing_sectors", self.bearing_sectors.is_some()),
                ("range_bins_m", self.range_bins_m.is_some()),
                ("position_sigma_m", self.position_sigma_m.is_some()),
                ("altitude_bins_m", self.altitude_bins_m.is_some()),
                (
                    "vertical_rate_bins_mps",
                    self.vertical_rate_bins_mps.is_some(),
                ),
                ("closing_within_s", self.closing_within_s.is_some()),
                ("closing_dmod_m", self.closing_dmod_m.is_some()),
            ];
            for (key, set) in informed_only {
                require(!set, "sensor", key, || {
                    format!("{key} applies only to observations = \"informed\" (this model's observations are \"lrn\")")
                })?;
            }
            return Ok(());
        }
        let sectors = self.sectors();
        require(
            (1..=MAX_SECTORS).contains(&sectors),
            "sensor",
            "bearing_sectors",
            || format!("bearing_sectors = {sectors} is out of range: expected 1 to {MAX_SECTORS}"),
        )?;
        let edges = self.bin_edges_m();
        require(
            edges.len() < MAX_RANGE_BINS as usize
                && edges
                    .iter()
                    .all(|e| e.is_finite() && *e > 0.0 && *e < range)
                && edges.windows(2).all(|w| w[0] < w[1]),
            "sensor",
            "range_bins_m",
            || {
                format!(
                    "range_bins_m = {edges:?} is out of range: expected at most {} ascending \
                     edges, each above 0 and below detection_range_m = {range}",
                    MAX_RANGE_BINS - 1
                )
            },
        )?;
        ascending_edges(
            "altitude_bins_m",
            self.altitude_edges_m(),
            "the intruder's altitude above own, m",
        )?;
        ascending_edges(
            "vertical_rate_bins_mps",
            self.rate_edges_mps(),
            "the intruder's vertical rate, up positive, m/s",
        )?;
        if let Some(tau) = self.closing_within_s {
            require(
                tau.is_finite() && tau > 0.0,
                "sensor",
                "closing_within_s",
                || format!("closing_within_s = {tau} must be a finite number of seconds above 0"),
            )?;
        }
        if let Some(dmod) = self.closing_dmod_m {
            require(
                self.closing_within_s.is_some(),
                "sensor",
                "closing_dmod_m",
                || {
                    "closing_dmod_m modifies closing_within_s's tau: set closing_within_s too"
                        .into()
                },
            )?;
            require(
                dmod.is_finite() && dmod >= 0.0 && dmod <= range,
                "sensor",
                "closing_dmod_m",
                || {
                    format!(
                        "closing_dmod_m = {dmod} is out of range: expected 0 to \
                         detection_range_m = {range}"
                    )
                },
            )?;
        }
        let sigma = self.position_sigma_m();
        require(
            sigma.is_finite() && sigma >= 0.0,
            "sensor",
            "position_sigma_m",
            || format!("position_sigma_m = {sigma} must be a finite number ≥ 0"),
        )
    }
}

/// Checks `[sensor] key`'s bin edges: at most [`MAX_ALTITUDE_BINS`] − 1, finite, ascending.
fn ascending_edges(key: &'static str, edges: &[f64], what: &str) -> Result<(), Invalid> {
    require(
        edges.len() < MAX_ALTITUDE_BINS as usize
            && edges.iter().all(|e| e.is_finite())
            && edges.windows(2).all(|w| w[0] < w[1]),
        "sensor",
        key,
        || {
            format!(
                "{key} = {edges:?} is out of range: expected at most {} ascending, finite \
                 edges ({what})",
                MAX_ALTITUDE_BINS - 1
            )
        },
    )
}

/// The most bearing sectors an informed sensor may have.
pub const MAX_SECTORS: u32 = 36;
/// The most range bins an informed sensor may have.
pub const MAX_RANGE_BINS: u32 = 8;
/// The most relative-altitude bins an informed sensor may have.
pub const MAX_ALTITUDE_BINS: u32 = 8;

/// Table 1 and γ.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rewards {
    /// Near mid-air collision: horizontal distance at or below this.
    pub nmac_radius_m: f64,
    pub nmac_reward: f64,
    pub bank_reward: f64,
    pub destination_reward: f64,
    pub discount: f64,
    /// Whether an NMAC is judged at the closest approach *during* each step (both aircraft
    /// fly straight lines after the turn, so it is exact) instead of only at the decisions,
    /// as the paper does. Intruders faster than own aircraft can pass through the NMAC disc
    /// between two decisions; the simulator always judges along the step. Unset: the
    /// paper's rule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nmac_along_step: Option<bool>,
}

/// Own aircraft's mission.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mission {
    /// Destination distance North of home (30 m in §4.1).
    pub length_m: f64,
    /// Arrival when within this distance of the destination (PX4's NAV_ACC_RAD default).
    pub destination_radius_m: f64,
    /// Episodes end after this many steps from first detection.
    pub max_steps: u32,
}

/// The intruder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Intruder {
    pub behaviour: IntruderBehaviour,
    /// The intruder's ground speed, drawn uniformly from [low, high] m/s once per
    /// encounter (b0's and the approach's). Unset: the paper's common speed,
    /// `dynamics.speed_mps`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed_range_mps: Option<[f64; 2]>,
    /// b0's intruders that fly another behaviour than `behaviour`: each behaviour's share
    /// of the encounters (0–1, at most 1 together), e.g. `{ circling = 0.1, intercepting =
    /// 0.1 }`; drawn once per encounter, before the approach. Empty: every intruder flies
    /// `behaviour` (and b0 draws nothing for it).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub mixture: BTreeMap<IntruderBehaviour, f64>,
}

/// The fastest intruder a model may describe, as a multiple of own speed.
pub const MAX_SPEED_RATIO: f64 = 10.0;

impl Intruder {
    /// The slowest and fastest intruder speed, m/s, for own speed `own_mps`.
    pub fn speed_bounds_mps(&self, own_mps: f64) -> [f64; 2] {
        self.speed_range_mps.unwrap_or([own_mps, own_mps])
    }
}

/// The third dimension: own aircraft may climb, descend or stop in a hover; the intruder
/// flies at its own altitude and vertical rate; an NMAC is a cylinder. Unset (no
/// `[vertical]` section): the paper's plane, unchanged. Altitudes are relative to the
/// mission's, up positive.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vertical {
    /// Vertical speed of the climb action and of a return to the mission's altitude from
    /// below, m/s.
    pub climb_rate_mps: f64,
    /// Vertical speed of the descend action and of a return from above, m/s.
    pub descent_rate_mps: f64,
    /// The NMAC cylinder's half-height: an NMAC is within `reward.nmac_radius_m`
    /// horizontally *and* this vertically, m.
    pub nmac_half_height_m: f64,
    /// Reward per metre of altitude changed, climbing, descending or returning (≤ 0).
    pub altitude_reward_per_m: f64,
    /// Reward of one step held in a hover, ≤ 0 (the time it loses is priced by the
    /// discount as well).
    pub hold_reward: f64,
    /// Own aircraft is back at the mission's altitude within this, m; arrival needs it.
    pub altitude_tolerance_m: f64,
    /// The intruder's altitude above own at first detection, uniform in [low, high], m.
    pub intruder_altitude_m: [f64; 2],
    /// The intruder's vertical rate, up positive, uniform in [low, high] per encounter, m/s.
    pub intruder_vertical_rate_mps: [f64; 2],
    /// The released aircraft keeps its avoidance altitude while an intruder is detected
    /// within this horizontal distance of it (as reported), m, and flies back to the
    /// mission's altitude otherwise. Unset: while any intruder is detected.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_altitude_within_m: Option<f64>,
    /// With `true`, the released aircraft keeps its avoidance altitude only for an intruder
    /// (within `hold_altitude_within_m`) that reads closing: one trailing or passing away no
    /// longer keeps it off the mission's altitude. Unset: closing or not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_altitude_while_closing: Option<bool>,
    /// The released aircraft also keeps its avoidance altitude while an intruder that reads
    /// closing is detected within this horizontal distance, m, however far beyond
    /// `hold_altitude_within_m`: it does not fly back to the mission's altitude into an
    /// intruder still approaching. Unset: only `hold_altitude_within_m` keeps it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold_altitude_closing_within_m: Option<f64>,
    /// The model's floor: own aircraft never descends more than this below the mission's
    /// altitude, m (a descent there is flown level), as the daemon's
    /// `[floor] max_below_mission_m`. Unset: no floor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub floor_below_m: Option<f64>,
}

impl Default for Vertical {
    fn default() -> Self {
        Vertical {
            climb_rate_mps: 1.5,
            descent_rate_mps: 1.0,
            nmac_half_height_m: 1.5,
            altitude_reward_per_m: -0.5,
            hold_reward: -1.0,
            altitude_tolerance_m: 0.5,
            intruder_altitude_m: [-5.0, 5.0],
            intruder_vertical_rate_mps: [-1.0, 1.0],
            hold_altitude_within_m: None,
            hold_altitude_while_closing: None,
            hold_altitude_closing_within_m: None,
            floor_below_m: None,
        }
    }
}

/// The nearest detected intruder, as the release's altitude rule ([`Vertical::keeps_altitude`])
/// sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Horizontal distance, as reported, m.
    pub distance_m: f64,
    /// Whether its observation reads closing (the paper's sensor: always).
    pub closing: bool,
}

/// The fastest vertical speed a model may describe, m/s (PX4's `MPC_Z_VEL_MAX_UP` allows 8).
pub const MAX_VERTICAL_SPEED_MPS: f64 = 8.0;

impl Vertical {
    /// The fastest a pursuing intruder ([`IntruderBehaviour::Pursuing`]) climbs or descends,
    /// m/s: the fastest rate b0 draws.
    pub fn pursuer_vertical_mps(&self) -> f64 {
        let [low, high] = self.intruder_vertical_rate_mps;
        low.abs().max(high.abs())
    }

    /// Whether the released aircraft keeps its altitude with `nearest` the nearest detected
    /// intruder (`None`: none detected).
    pub fn keeps_altitude(&self, nearest: Option<Nearest>) -> bool {
        nearest.is_some_and(|n| {
            let near = self
                .hold_altitude_within_m
                .is_none_or(|within| n.distance_m < within)
                && (n.closing || self.hold_altitude_while_closing != Some(true));
            let approaching = n.closing
                && self
                    .hold_altitude_closing_within_m
                    .is_some_and(|within| n.distance_m < within);
            near || approaching
        })
    }

    fn validate(&self, sensor: &Sensor, protocol: &Protocol) -> Result<(), Invalid> {
        if let Some(floor) = self.floor_below_m {
            require(
                floor.is_finite() && floor >= 0.0,
                "vertical",
                "floor_below_m",
                || format!("floor_below_m = {floor} must be a finite number of metres ≥ 0"),
            )?;
        }
        for (key, set) in [
            (
                "hold_altitude_while_closing",
                self.hold_altitude_while_closing.is_some(),
            ),
            (
                "hold_altitude_closing_within_m",
                self.hold_altitude_closing_within_m.is_some(),
            ),
        ] {
            let message = || {
                format!(
                    "{key} needs observations = \"informed\" (the paper's sensor cannot tell \
                     closing from opening)"
                )
            };
            require(
                !set || !sensor.observations.is_lrn(),
                "vertical",
                key,
                message,
            )?;
        }
        for (key, value) in [
            ("hold_altitude_within_m", self.hold_altitude_within_m),
            (
                "hold_altitude_closing_within_m",
                self.hold_altitude_closing_within_m,
            ),
        ] {
            let Some(within) = value else { continue };
            let range = sensor.detection_range_m;
            let message = || {
                format!(
                    "{key} = {within} is out of range: expected a distance above 0 and at most \
                     sensor.detection_range_m = {range}"
                )
            };
            require(
                within.is_finite() && within > 0.0 && within <= range,
                "vertical",
                key,
                message,
            )?;
        }
        for (key, v) in [
            ("climb_rate_mps", self.climb_rate_mps),
            ("descent_rate_mps", self.descent_rate_mps),
        ] {
            require(
                v.is_finite() && v > 0.0 && v <= MAX_VERTICAL_SPEED_MPS,
                "vertical",
                key,
                || {
                    format!(
                        "{key} = {v} is out of range: expected a vertical speed above 0 and at \
                         most {MAX_VERTICAL_SPEED_MPS} m/s"
                    )
                },
            )?;
        }
        positive("vertical", "nmac_half_height_m", self.nmac_half_height_m)?;
        positive(
            "vertical",
            "altitude_tolerance_m",
            self.altitude_tolerance_m,
        )?;
        let per_m = self.altitude_reward_per_m;
        require(
            per_m.is_finite() && per_m <= 0.0,
            "vertical",
            "altitude_reward_per_m",
            || format!("altitude_reward_per_m = {per_m} must be a finite number ≤ 0 (a cost)"),
        )?;
        let hold = self.hold_reward;
        require(
            hold.is_finite() && hold <= 0.0,
            "vertical",
            "hold_reward",
            || format!("hold_reward = {hold} must be a finite number ≤ 0 (hovering must not pay)"),
        )?;
        for (key, [low, high]) in [
            ("intruder_altitude_m", self.intruder_altitude_m),
            (
                "intruder_vertical_rate_mps",
                self.intruder_vertical_rate_mps,
            ),
        ] {
            require(
                low.is_finite() && high.is_finite() && low <= high,
                "vertical",
                key,
                || {
                    format!("{key} = [{low}, {high}] is out of range: expected [low, high] with low ≤ high")
                },
            )?;
        }
        let [low, high] = self.intruder_vertical_rate_mps;
        require(
            low.abs().max(high.abs()) <= MAX_VERTICAL_SPEED_MPS,
            "vertical",
            "intruder_vertical_rate_mps",
            || {
                format!(
                    "intruder_vertical_rate_mps = [{low}, {high}] is out of range: expected \
                     rates within ±{MAX_VERTICAL_SPEED_MPS} m/s"
                )
            },
        )?;
        require(
            protocol.release_flight() == ReleaseFlight::Direct,
            "protocol",
            "release_flight",
            || {
                "a 3-D model ([vertical]) needs release_flight = \"direct\": the released \
                 aircraft flies back to the mission's altitude on its way to the destination"
                    .into()
            },
        )?;
        require(
            sensor.altitude_bins_m.is_none() || !sensor.observations.is_lrn(),
            "sensor",
            "altitude_bins_m",
            || "altitude_bins_m applies only to observations = \"informed\"".into(),
        )
    }
}

/// Which distribution b0, the belief at first detection, is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InitialBeliefKind {
    /// The reference implementation's b0: own `destination_ahead_m` short of the
    /// destination, heading to it; the intruder uniform (by area) in the detection
    /// half-disc beyond `min_range_m`, with a uniform heading.
    Sector,
    /// Simulated first detections: an intruder starts uniformly in a disc of
    /// `spawn_radius_m` around the mission's midpoint and both fly until it is detected.
    Approach,
    /// Simulated first detections of the simulator's own scenarios (`sim campaign
    /// --scenario`), drawn by the weights in `scenarios`: the objective the solver
    /// optimises is then the mix of encounters the campaigns judge a policy by.
    Scenarios,
}

/// How b0 is generated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialBelief {
    pub kind: InitialBeliefKind,
    /// `sector`: distance from own aircraft to the destination at detection.
    pub destination_ahead_m: f64,
    /// `sector`: the intruder is at least this far at detection.
    pub min_range_m: f64,
    /// `approach`: radius of the spawn disc around the mission's midpoint.
    pub spawn_radius_m: f64,
    /// `approach`: steps flown before an intruder that was never detected is discarded.
    pub max_approach_steps: u32,
    /// `approach`: the fraction of b0 drawn from the `sector` distribution instead — late
    /// detections, an intruder first seen anywhere in the sensor's half-disc (after a gap
    /// in the telemetry, a restart, or an intruder that appears close).
    pub late_fraction: f64,
    /// `scenarios`: each scenario's weight in b0 (relative, > 0), e.g. `{ head-on = 1,
    /// crossing = 2 }`; single-intruder scenarios only.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub scenarios: BTreeMap<Scenario, f64>,
}

/// How own aircraft flies to the destination while the collision avoidance is released
/// (the model's default policy).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReleaseFlight {
    /// The paper's: the model's own discrete turn towards the destination each step
    /// (`Pose::turn_towards`), then one step.
    #[default]
    Turn,
    /// Straight at the destination at once, as PX4's mission mode flies to its waypoint.
    Direct,
}

/// How a policy graph is walked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Protocol {
    /// The most steps in a row the graph may go on commanding while the intruder is not
    /// detected (N edges followed); the next N hands control back. 0 is the paper's §4.1
    /// executor, where N always releases.
    pub max_unseen_steps: u32,
    /// Informed sensor only: an intruder that is opening in a range bin that starts at or
    /// beyond this distance (m; one of `sensor.range_bins_m`, or 0 for any opening
    /// intruder) is clear, and its observation hands control back at once. Unset: only N
    /// releases.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clear_range_m: Option<f64>,
    /// How own aircraft flies while released: `"turn"` (the paper's default policy, the
    /// model's discrete turns) or `"direct"` (straight at the destination, as PX4's mission
    /// mode does). Unset: `"turn"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub release_flight: Option<ReleaseFlight>,
    /// Informed sensor only: `false` keeps the graph in charge while an intruder is detected
    /// and closing, so that it hands control back only on N or an opening intruder. Unset:
    /// `true`, the graph may release on any observation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub release_while_closing: Option<bool>,
}

impl Protocol {
    /// How own aircraft flies while released.
    pub fn release_flight(&self) -> ReleaseFlight {
        self.release_flight.unwrap_or_default()
    }
}

impl ModelParams {
    /// `initial_belief.scenarios`: set exactly when `kind = "scenarios"`, positive weights,
    /// scenarios of one intruder that this model can fly (a 3-D one needs `[vertical]`).
    fn validate_scenarios(&self) -> Result<(), Invalid> {
        let b = &self.initial_belief;
        let by_scenarios = b.kind == InitialBeliefKind::Scenarios;
        require(
            by_scenarios != b.scenarios.is_empty(),
            "initial_belief",
            "scenarios",
            || {
                if by_scenarios {
                    "kind = \"scenarios\" needs the scenarios and their weights, e.g. \
                     scenarios = { head-on = 1, crossing = 1 }"
                        .into()
                } else {
                    "scenarios is read only with kind = \"scenarios\"".into()
                }
            },
        )?;
        for (scenario, weight) in &b.scenarios {
            require(
                weight.is_finite() && *weight > 0.0,
                "initial_belief",
                "scenarios",
                || format!("scenarios: {scenario} = {weight} must be a weight above 0"),
            )?;
            require(
                scenario.intruder_count() == 1,
                "initial_belief",
                "scenarios",
                || {
                    format!(
                        "scenarios: {scenario} has {} intruders; the model has one",
                        scenario.intruder_count()
                    )
                },
            )?;
            require(
                !scenario.is_3d() || self.vertical.is_some(),
                "initial_belief",
                "scenarios",
                || {
                    format!("scenarios: {scenario} leaves the mission's altitude and needs a 3-D model ([vertical])")
                },
            )?;
        }
        Ok(())
    }
}

/// All parameters of the encounter model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ModelParams {
    pub dynamics: Dynamics,
    pub sensor: Sensor,
    pub reward: Rewards,
    pub mission: Mission,
    pub intruder: Intruder,
    pub initial_belief: InitialBelief,
    pub protocol: Protocol,
    /// The third dimension (`[vertical]`); unset: the paper's plane.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vertical: Option<Vertical>,
}

impl Default for Dynamics {
    fn default() -> Self {
        Dynamics {
            bank_angle_rad: std::f64::consts::FRAC_PI_6,
            speed_mps: 1.0,
            flight_time_s: 1.0,
            decision_period_s: 1.0,
        }
    }
}
impl Default for Sensor {
    fn default() -> Self {
        Sensor {
            detection_range_m: 10.0,
            observations: ObservationKind::Lrn,
            bearing_sectors: None,
            range_bins_m: None,
            position_sigma_m: None,
            altitude_bins_m: None,
            vertical_rate_bins_mps: None,
            closing_within_s: None,
            closing_dmod_m: None,
        }
    }
}
impl Default for Rewards {
    fn default() -> Self {
        Rewards {
            nmac_radius_m: 2.0,
            nmac_reward: -100.0,
            bank_reward: -1.0,
            destination_reward: 100.0,
            discount: 0.95,
            nmac_along_step: None,
        }
    }
}
impl Default for Mission {
    fn default() -> Self {
        Mission {
            length_m: 30.0,
            destination_radius_m: 2.0,
            max_steps: 60,
        }
    }
}
impl Default for Intruder {
    fn default() -> Self {
        Intruder {
            behaviour: IntruderBehaviour::Random,
            speed_range_mps: None,
            mixture: BTreeMap::new(),
        }
    }
}
impl Default for InitialBelief {
    fn default() -> Self {
        InitialBelief {
            kind: InitialBeliefKind::Sector,
            destination_ahead_m: 20.0,
            min_range_m: 2.0,
            spawn_radius_m: 25.0,
            max_approach_steps: 40,
            late_fraction: 0.0,
            scenarios: BTreeMap::new(),
        }
    }
}

impl Default for Protocol {
    fn default() -> Self {
        Protocol {
            max_unseen_steps: 3,
            clear_range_m: None,
            release_flight: None,
            release_while_closing: None,
        }
    }
}

/// A parameter that failed validation: its section, key and what was expected.
#[derive(Clone, Debug, PartialEq)]
pub struct Invalid {
    pub section: &'static str,
    pub key: &'static str,
    pub message: String,
}

impl Invalid {
    /// The error located in the file the parameters came from.
    pub fn locate(self, source: &Source) -> ConfigError {
        source.invalid(self.section, self.key, self.message)
    }
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.section, self.key, self.message)
    }
}

/// `Ok` if `ok`, otherwise the error for `section.key` with `message`.
pub(crate) fn require(
    ok: bool,
    section: &'static str,
    key: &'static str,
    message: impl FnOnce() -> String,
) -> Result<(), Invalid> {
    if ok {
        Ok(())
    } else {
        Err(Invalid {
            section,
            key,
            message: message(),
        })
    }
}

pub(crate) fn positive(section: &'static str, key: &'static str, v: f64) -> Result<(), Invalid> {
    require(v.is_finite() && v > 0.0, section, key, || {
        format!("{key} = {v} must be a positive, finite number")
    })
}

fn finite(section: &'static str, key: &'static str, v: f64) -> Result<(), Invalid> {
    require(v.is_finite(), section, key, || {
        format!("{key} = {v} must be a finite number")
    })
}

impl ModelParams {
    /// Checks every parameter's range; the first violation is returned.
    pub fn validate(&self) -> Result<(), Invalid> {
        let d = &self.dynamics;
        positive("dynamics", "bank_angle_rad", d.bank_angle_rad)?;
        require(
            d.bank_angle_rad < std::f64::consts::PI,
            "dynamics",
            "bank_angle_rad",
            || {
                format!(
                    "bank_angle_rad = {} must be below π (a half turn)",
                    d.bank_angle_rad
                )
            },
        )?;
        positive("dynamics", "speed_mps", d.speed_mps)?;
        positive("dynamics", "flight_time_s", d.flight_time_s)?;
        positive("dynamics", "decision_period_s", d.decision_period_s)?;
        self.sensor.validate()?;
        let range = self.sensor.detection_range_m;
        let r = &self.reward;
        positive("reward", "nmac_radius_m", r.nmac_radius_m)?;
        require(r.nmac_radius_m < range, "reward", "nmac_radius_m", || {
            format!(
                "nmac_radius_m = {} must be below sensor.detection_range_m = {range}",
                r.nmac_radius_m
            )
        })?;
        // Only arrival may pay: the upper bound (`EncounterModel::upper_bound`) counts nothing
        // else, and the solver's and the hindsight bound's validity rest on it.
        for (key, v, what) in [
            ("nmac_reward", r.nmac_reward, "an NMAC"),
            ("bank_reward", r.bank_reward, "banking"),
        ] {
            require(v.is_finite() && v <= 0.0, "reward", key, || {
                format!("{key} = {v} must be a finite number ≤ 0 ({what} must not pay)")
            })?;
        }
        finite("reward", "destination_reward", r.destination_reward)?;
        require(
            r.discount.is_finite() && (0.0..1.0).contains(&r.discount),
            "reward",
            "discount",
            || {
                format!(
                    "discount = {} is out of range: expected 0 ≤ discount < 1",
                    r.discount
                )
            },
        )?;
        if let Some([low, high]) = self.intruder.speed_range_mps {
            let fastest = MAX_SPEED_RATIO * d.speed_mps;
            require(
                low.is_finite() && high.is_finite() && 0.0 < low && low <= high && high <= fastest,
                "intruder",
                "speed_range_mps",
                || {
                    format!(
                        "speed_range_mps = [{low}, {high}] is out of range: expected [low, high] \
                         with 0 < low ≤ high ≤ {fastest} ({MAX_SPEED_RATIO}× dynamics.speed_mps)"
                    )
                },
            )?;
        }
        let pursuer_key = if self.intruder.behaviour == IntruderBehaviour::Pursuing {
            Some("behaviour")
        } else if self
            .intruder
            .mixture
            .contains_key(&IntruderBehaviour::Pursuing)
        {
            Some("mixture")
        } else {
            None
        };
        if let Some(key) = pursuer_key {
            require(self.vertical.is_some(), "intruder", key, || {
                "a pursuing intruder follows own altitude and needs a 3-D model ([vertical]); \
                 in the plane use intercepting"
                    .into()
            })?;
        }
        let shares: f64 = self.intruder.mixture.values().sum();
        for (behaviour, share) in &self.intruder.mixture {
            require(
                share.is_finite() && (0.0..=1.0).contains(share) && shares <= 1.0,
                "intruder",
                "mixture",
                || {
                    format!(
                        "mixture: {} = {share} is out of range: expected shares from 0 to 1 \
                         that add up to at most 1 (they add up to {shares})",
                        behaviour.name()
                    )
                },
            )?;
        }
        let m = &self.mission;
        positive("mission", "length_m", m.length_m)?;
        positive("mission", "destination_radius_m", m.destination_radius_m)?;
        require(
            m.destination_radius_m < m.length_m,
            "mission",
            "destination_radius_m",
            || {
                format!(
                "destination_radius_m = {} must be below length_m = {} (home would already be at the destination)",
                m.destination_radius_m, m.length_m
            )
            },
        )?;
        require(m.max_steps >= 1, "mission", "max_steps", || {
            "max_steps must be at least 1".into()
        })?;
        let b = &self.initial_belief;
        positive(
            "initial_belief",
            "destination_ahead_m",
            b.destination_ahead_m,
        )?;
        require(
            b.destination_ahead_m <= m.length_m && b.destination_ahead_m > m.destination_radius_m,
            "initial_belief",
            "destination_ahead_m",
            || {
                format!(
                    "destination_ahead_m = {} must lie between mission.destination_radius_m = {} and mission.length_m = {}",
                    b.destination_ahead_m, m.destination_radius_m, m.length_m
                )
            },
        )?;
        require(
            b.min_range_m.is_finite() && b.min_range_m >= 0.0 && b.min_range_m < range,
            "initial_belief",
            "min_range_m",
            || {
                format!(
                    "min_range_m = {} must be ≥ 0 and below sensor.detection_range_m = {range}",
                    b.min_range_m
                )
            },
        )?;
        positive("initial_belief", "spawn_radius_m", b.spawn_radius_m)?;
        require(
            b.max_approach_steps >= 1,
            "initial_belief",
            "max_approach_steps",
            || "max_approach_steps must be at least 1".into(),
        )?;
        require(
            (0.0..=1.0).contains(&b.late_fraction),
            "initial_belief",
            "late_fraction",
            || {
                format!(
                    "late_fraction = {} must lie between 0 and 1",
                    b.late_fraction
                )
            },
        )?;
        self.validate_scenarios()?;
        if self.protocol.release_while_closing.is_some() {
            require(
                !self.sensor.observations.is_lrn(),
                "protocol",
                "release_while_closing",
                || {
                    "release_while_closing applies only to sensor.observations = \"informed\" (the paper's L/R/N does not say whether an intruder closes)".into()
                },
            )?;
        }
        if let Some(clear) = self.protocol.clear_range_m {
            require(
                !self.sensor.observations.is_lrn(),
                "protocol",
                "clear_range_m",
                || {
                    "clear_range_m applies only to sensor.observations = \"informed\" (this model's observations are \"lrn\")".into()
                },
            )?;
            let edges = self.sensor.bin_edges_m();
            require(
                clear == 0.0 || edges.contains(&clear),
                "protocol",
                "clear_range_m",
                || {
                    format!("clear_range_m = {clear} must be 0 or one of sensor.range_bins_m = {edges:?} (a clear intruder is one a whole range bin beyond it)")
                },
            )?;
        }
        match &self.vertical {
            Some(v) => v.validate(&self.sensor, &self.protocol)?,
            None => {
                for (key, set) in [
                    ("altitude_bins_m", self.sensor.altitude_bins_m.is_some()),
                    (
                        "vertical_rate_bins_mps",
                        self.sensor.vertical_rate_bins_mps.is_some(),
                    ),
                ] {
                    require(!set, "sensor", key, || {
                        format!("{key} needs a 3-D model (a [vertical] section)")
                    })?;
                }
            }
        }
        let unseen = self.protocol.max_unseen_steps;
        require(
            unseen <= m.max_steps,
            "protocol",
            "max_unseen_steps",
            || {
                format!(
                    "max_unseen_steps = {unseen} must be at most mission.max_steps = {} (the \
                     solver never sees a walk longer than an episode)",
                    m.max_steps
                )
            },
        )
    }

    /// SHA-256 of the parameters' canonical JSON: equal parameters, equal fingerprint.
    pub fn fingerprint(&self) -> String {
        let json = serde_json::to_string(self).expect("parameters serialise");
        crate::pomdp::policy_file::sha256(json.as_bytes())
    }

    /// Distance flown per step (u·Δt_f).
    pub fn step_length_m(&self) -> f64 {
        self.dynamics.speed_mps * self.dynamics.flight_time_s
    }

    /// Whether an NMAC is judged along each step (`reward.nmac_along_step`).
    pub fn nmac_along_step(&self) -> bool {
        self.reward.nmac_along_step.unwrap_or(false)
    }

    /// Reads, parses and validates a model file.
    pub fn load(path: &std::path::Path) -> Result<ModelParams, ConfigError> {
        let (mut params, source): (ModelParams, Source) = crate::config::load(path)?;
        params.validate().map_err(|e| e.locate(&source))?;
        params.sensor = params.sensor.with_explicit_defaults();
        Ok(params)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_values_and_valid() {
        let p = ModelParams::default();
        assert!(p.validate().is_ok());
        assert_eq!(p.sensor.detection_range_m, 10.0);
        assert_eq!(p.reward.nmac_radius_m, 2.0);
        assert_eq!(p.reward.discount, 0.95);
        assert_eq!(p.step_length_m(), 1.0);
        assert!((p.dynamics.bank_angle_rad - std::f64::consts::PI / 6.0).abs() < 1e-15);
    }

    #[test]
    fn fingerprint_changes_with_any_parameter() {
        let a = ModelParams::default();
        let mut b = a.clone();
        b.reward.discount = 0.9;
        assert_eq!(a.fingerprint(), ModelParams::default().fingerprint());
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert!(a.fingerprint().starts_with("sha256:") && a.fingerprint().len() == 71);
    }

    #[test]
    fn out_of_range_values_are_named() {
        let mut p = ModelParams::default();
        p.reward.discount = 1.0;
        assert_eq!(p.validate().unwrap_err().key, "discount");
        let mut p = ModelParams::default();
        p.sensor.detection_range_m = 0.0;
        assert_eq!(p.validate().unwrap_err().key, "detection_range_m");
        for range in [[0.0, 1.0], [2.0, 1.0], [1.0, 10.5], [f64::NAN, 1.0]] {
            let mut p = ModelParams::default();
            p.intruder.speed_range_mps = Some(range);
            let e = p.validate().unwrap_err();
            assert_eq!(
                (e.section, e.key),
                ("intruder", "speed_range_mps"),
                "{range:?}"
            );
            assert!(e.message.contains("0 < low ≤ high ≤ 10"), "{}", e.message);
        }
        let mut p = ModelParams::default();
        p.dynamics.speed_mps = f64::NAN;
        assert!(p
            .validate()
            .unwrap_err()
            .message
            .contains("positive, finite"));
    }

    #[test]
    fn a_pursuer_in_altitude_needs_a_3d_model() {
        let mut p = ModelParams::default();
        p.intruder.mixture = [(IntruderBehaviour::Pursuing, 0.1)].into();
        let e = p.validate().unwrap_err();
        assert_eq!((e.section, e.key), ("intruder", "mixture"));
        assert!(
            e.message.contains("needs a 3-D model ([vertical])"),
            "{}",
            e.message
        );
        p.intruder.mixture.clear();
        p.intruder.behaviour = IntruderBehaviour::Pursuing;
        assert_eq!(p.validate().unwrap_err().key, "behaviour");
        p.protocol.release_flight = Some(ReleaseFlight::Direct);
        p.vertical = Some(Vertical::default());
        assert!(p.validate().is_ok());
    }

    #[test]
    fn a_b0_of_scenarios_names_what_it_cannot_fly() {
        let with = |scenarios: &[(Scenario, f64)]| {
            let mut p = ModelParams::default();
            p.initial_belief.kind = InitialBeliefKind::Scenarios;
            p.initial_belief.scenarios = scenarios.iter().copied().collect();
            p
        };
        let refused = |p: ModelParams, expected: &str| {
            let e = p.validate().unwrap_err();
            assert_eq!((e.section, e.key), ("initial_belief", "scenarios"));
            assert!(e.message.contains(expected), "{}", e.message);
        };
        refused(with(&[]), "needs the scenarios and their weights");
        refused(
            with(&[(Scenario::HeadOn, 1.0), (Scenario::Crossing, 0.0)]),
            "crossing = 0 must be a weight above 0",
        );
        refused(
            with(&[(Scenario::TwoIntruders, 1.0)]),
            "two-intruders has 2 intruders; the model has one",
        );
        refused(
            with(&[(Scenario::ClimbingThrough, 1.0)]),
            "climbing-through leaves the mission's altitude and needs a 3-D model",
        );
        let mut stray = with(&[(Scenario::HeadOn, 1.0)]);
        stray.initial_belief.kind = InitialBeliefKind::Approach;
        refused(stray, "read only with kind = \"scenarios\"");
        assert!(with(&[(Scenario::HeadOn, 1.0), (Scenario::Crossing, 2.0)])
            .validate()
            .is_ok());
    }

    #[test]
    fn scenario_weights_are_read_by_the_scenarios_names() {
        let p: ModelParams = toml::from_str(
            "[initial_belief]\nkind = \"scenarios\"\nscenarios = { head-on = 1, fast-crossing = 2.5 }\n",
        )
        .unwrap();
        assert_eq!(
            p.initial_belief.scenarios,
            [(Scenario::HeadOn, 1.0), (Scenario::FastCrossing, 2.5)].into()
        );
        let e = toml::from_str::<ModelParams>("[initial_belief]\nscenarios = { headon = 1 }\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown scenario \"headon\"; expected one of opposite, random, head-on"),
            "{e}"
        );
    }

    #[test]
    fn only_arrival_may_pay() {
        let mut p = ModelParams::default();
        p.reward.bank_reward = 0.5;
        let e = p.validate().unwrap_err();
        assert_eq!((e.section, e.key), ("reward", "bank_reward"));
        assert_eq!(
            e.message,
            "bank_reward = 0.5 must be a finite number ≤ 0 (banking must not pay)"
        );
        let mut p = ModelParams::default();
        p.reward.nmac_reward = 10.0;
        assert_eq!(p.validate().unwrap_err().key, "nmac_reward");
        p.reward.nmac_reward = 0.0;
        p.reward.bank_reward = 0.0;
        assert!(p.validate().is_ok(), "a zero price is allowed");
    }
}
