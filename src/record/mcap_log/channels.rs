//! The channels of `flight.mcap`: topic names, schema names and the JSON
//! Schema of each, in the subset of JSON Schema that Foxglove reads.

use serde_json::{json, Value};

use crate::supervisor::Phase;

/// A channel of `flight.mcap`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Vehicle position and velocity of each logged state.
    State,
    /// The reference the controller tracked at that state (when flying one).
    Reference,
    /// The thrust setpoint that answered the state.
    Setpoint,
    /// The supervisor phase at each state.
    Phase,
    /// Learning telemetry: iteration, Bellman residual, cost rate.
    Learning,
    /// The 24 weights.
    Weights,
    /// Mass in use, estimate, truth.
    Mass,
    /// Mission, controller and failsafe events.
    Events,
    /// The policy iterations of each batch solve taken (paper Fig. 4): one
    /// message per iterate, from the actor the solve started from.
    Solve,
}

impl Topic {
    /// Every channel, in [`Topic::index`] order.
    pub const ALL: [Topic; 9] = [
        Topic::State,
        Topic::Reference,
        Topic::Setpoint,
        Topic::Phase,
        Topic::Learning,
        Topic::Weights,
        Topic::Mass,
        Topic::Events,
        Topic::Solve,
    ];

    /// Position in [`Topic::ALL`]; an exhaustive match, so that a new
    /// channel cannot be left out of the table without the compiler saying so.
    pub fn index(self) -> usize {
        match self {
            Topic::State => 0,
            Topic::Reference => 1,
            Topic::Setpoint => 2,
            Topic::Phase => 3,
            Topic::Learning => 4,
            Topic::Weights => 5,
            Topic::Mass => 6,
            Topic::Events => 7,
            Topic::Solve => 8,
        }
    }

    /// The topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "/irl/state",
            Topic::Reference => "/irl/reference",
            Topic::Setpoint => "/irl/setpoint",
            Topic::Phase => "/irl/phase",
            Topic::Learning => "/irl/learning",
            Topic::Weights => "/irl/weights",
            Topic::Mass => "/irl/mass",
            Topic::Events => "/irl/events",
            Topic::Solve => "/irl/solve",
        }
    }

    /// The schema's name (what Foxglove shows as the message type).
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::State => "irl_pilot.State",
            Topic::Reference => "irl_pilot.Reference",
            Topic::Setpoint => "irl_pilot.Setpoint",
            Topic::Phase => "irl_pilot.Phase",
            Topic::Learning => "irl_pilot.Learning",
            Topic::Weights => "irl_pilot.Weights",
            Topic::Mass => "irl_pilot.Mass",
            Topic::Events => "irl_pilot.Event",
            Topic::Solve => "irl_pilot.SolveIterate",
        }
    }

    /// The JSON Schema of the channel's messages: every field with its
    /// type, required but for [`OPTIONAL`], nothing else allowed. Only the
    /// subset Foxglove's JSON Schema reader takes: one `type` per field
    /// (it refuses `["number", "null"]`, and with it the whole channel),
    /// arrays of one item type, `oneOf` of numeric constants.
    pub fn schema(self) -> Value {
        let t = (
            "t_s",
            number("vehicle time, s since boot (the message's log time, in ns)"),
        );
        let phase = (
            "phase",
            json!({"type": "string", "enum": PHASES.map(phase_name),
                   "description": "supervisor phase"}),
        );
        // `oneOf` of numeric constants: Foxglove shows the phase's name
        // beside the number.
        let phase_code = (
            "phase_code",
            json!({"type": "integer",
                   "oneOf": PHASES.map(|p| json!({"const": phase_code(p), "title": phase_name(p)})),
                   "description": "the phase as a number, to plot"}),
        );
        let props: Vec<(&str, Value)> = match self {
            Topic::State => vec![
                t,
                ("pos_ned_m", vec3("position, local NED, m")),
                ("vel_ned_mps", vec3("velocity, local NED, m/s")),
            ],
            Topic::Reference => vec![t, ("ref_ned_m", vec3("reference position, local NED, m"))],
            Topic::Setpoint => vec![
                t,
                ("thrust_norm", number("commanded normalised thrust, 0-1")),
            ],
            Topic::Phase => vec![t, phase, phase_code],
            Topic::Learning => vec![
                t,
                phase,
                phase_code,
                (
                    "iteration",
                    json!({"type": "integer", "minimum": 0, "description": "policy iteration count"}),
                ),
                (
                    "bellman_residual",
                    number("Bellman residual of the last solve (null before the first: NaN)"),
                ),
                ("cost_rate", number("cost rate, the integrand of (14)")),
                (
                    "velocity_offset_ned_mps",
                    vec3(
                        "offset of the velocity estimate against the rate of the position \
                         estimate, NED, m/s (absent: not estimated)",
                    ),
                ),
            ],
            Topic::Weights => vec![
                t,
                (
                    "weights",
                    json!({"type": "array", "items": {"type": "number"}, "minItems": 24,
                           "maxItems": 24,
                           "description": "the 24 weights in the paper's order: the 9 critic \
                                           weights, then actor x, y, z (5 each)"}),
                ),
            ],
            Topic::Mass => vec![
                t,
                ("mass_kg", number("mass used in (12), kg")),
                (
                    "estimated_mass_kg",
                    number("the mass estimator's estimate, kg (absent: estimator off)"),
                ),
                (
                    "true_mass_kg",
                    number("true mass, kg (in-process SITL only; absent otherwise)"),
                ),
            ],
            Topic::Events => vec![
                t,
                (
                    "kind",
                    json!({"type": "string", "description": "what happened (snake_case)"}),
                ),
                (
                    "text",
                    json!({"type": "string", "description": "human-readable text (also sent as STATUSTEXT)"}),
                ),
            ],
            Topic::Solve => vec![
                t,
                (
                    "episode",
                    json!({"type": "integer", "minimum": 0,
                           "description": "learning episode (a new one after re-learning)"}),
                ),
                ("mass_kg", number("mass in (12) the solve's data were flown at, kg")),
                (
                    "iteration",
                    json!({"type": "integer", "minimum": 0,
                           "description": "policy iteration within the solve (0: the actor it started from)"}),
                ),
                ("actor", array(15, "actor weights (55)-(57): x, y, z, 5 each")),
                (
                    "critic",
                    array(9, "critic weights (54) of the policy before this iterate's actor (absent at iteration 0)"),
                ),
                (
                    "optimal_actor",
                    array(15, "closed-form optimum for mass_kg, actor x, y, z"),
                ),
                ("optimal_critic", array(9, "closed-form optimum for mass_kg, critic")),
            ],
        };
        let required: Vec<&str> = props
            .iter()
            .map(|(k, _)| *k)
            .filter(|k| !OPTIONAL.contains(k))
            .collect();
        let properties: serde_json::Map<String, Value> =
            props.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        json!({
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.schema_name(),
            "type": "object",
            "properties": properties,
            "required": required,
            "additionalProperties": false,
        })
    }
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn array(n: usize, description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
           "description": description})
}

fn vec3(description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
           "description": description})
}

/// Fields left out of a message when the JSON log has them null or
/// absent (an `Option` that is `None`): never a JSON null, which
/// Foxglove's schema types cannot say.
pub const OPTIONAL: [&str; 4] = [
    "velocity_offset_ned_mps",
    "estimated_mass_kg",
    "true_mass_kg",
    "critic",
];

/// Every phase, in [`phase_code`] order.
pub const PHASES: [Phase; 5] = [
    Phase::Learning,
    Phase::Switching,
    Phase::Learned,
    Phase::Fallback,
    Phase::Behaviour,
];

/// The phase as a number a plot can draw (PlotJuggler plots no strings).
pub fn phase_code(p: Phase) -> u8 {
    match p {
        Phase::Learning => 0,
        Phase::Switching => 1,
        Phase::Learned => 2,
        Phase::Fallback => 3,
        Phase::Behaviour => 4,
    }
}

fn phase_name(p: Phase) -> String {
    serde_json::to_value(p)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}
