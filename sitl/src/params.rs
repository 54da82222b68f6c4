//! The parameter table behind PARAM_REQUEST_LIST / READ / SET.
//!
//! Integers go on the wire PX4-style, *bytewise* (the i32's bits in the f32
//! field, AUTOPILOT_VERSION announces PARAM_ENCODE_BYTEWISE); floats as they are.

use crate::sim::Sim;
use crate::vehicle::Vehicle;

/// A parameter value with its MAVLink type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int32(i32),
    Real32(f32),
}

impl ParamValue {
    /// The f32 carried in PARAM_VALUE.param_value.
    pub fn wire(self) -> f32 {
        match self {
            ParamValue::Int32(i) => f32::from_bits(i as u32),
            ParamValue::Real32(f) => f,
        }
    }
}

/// Parameter names, in index order.
pub const NAMES: [&str; 12] = [
    "MAV_SYS_ID",
    "MPC_THR_HOVER",
    "COM_OF_LOSS_T",
    "COM_OBL_RC_ACT",
    "COM_FAIL_ACT_T",
    "COM_DISARM_LAND",
    "COM_DISARM_PRFLT",
    "MIS_TAKEOFF_ALT",
    "MPC_LAND_SPEED",
    "SIH_MASS",
    "SIH_T_MAX",
    "THR_MDL_FAC",
];

/// Why a PARAM_SET was not applied.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {0}")]
    Unknown(String),
    #[error("parameter {0} is read-only")]
    ReadOnly(&'static str),
    #[error("value out of range for {0}")]
    Range(&'static str),
}

/// Index of a name.
pub fn index_of(name: &str) -> Option<usize> {
    NAMES.iter().position(|n| *n == name)
}

/// Read parameter `i`.
pub fn get(i: usize, v: &Vehicle, sim: &Sim) -> Option<ParamValue> {
    let p = &v.params;
    Some(match *NAMES.get(i)? {
        "MAV_SYS_ID" => ParamValue::Int32(p.mav_sys_id),
        "MPC_THR_HOVER" => ParamValue::Real32(p.mpc_thr_hover as f32),
        "COM_OF_LOSS_T" => ParamValue::Real32(p.com_of_loss_t_s as f32),
        "COM_OBL_RC_ACT" => ParamValue::Int32(p.com_obl_rc_act),
        "COM_FAIL_ACT_T" => ParamValue::Real32(p.com_fail_act_t_s as f32),
        "COM_DISARM_LAND" => ParamValue::Real32(p.com_disarm_land_s as f32),
        "COM_DISARM_PRFLT" => ParamValue::Real32(p.com_disarm_prflt_s as f32),
        "MIS_TAKEOFF_ALT" => ParamValue::Real32(p.mis_takeoff_alt_m as f32),
        "MPC_LAND_SPEED" => ParamValue::Real32(p.mpc_land_speed_mps as f32),
        "SIH_MASS" => ParamValue::Real32(sim.mass_kg() as f32),
        // SIH_T_MAX is per rotor (PX4 SIH quad: 4 rotors)
        "SIH_T_MAX" => ParamValue::Real32((sim.max_thrust_n() / 4.0) as f32),
        "THR_MDL_FAC" => ParamValue::Real32(sim.scenario().vehicle.thrust_curve_factor as f32),
        _ => return None,
    })
}

/// Set a parameter from its wire value. MAV_SYS_ID is stored but, as on PX4,
/// takes effect only after a restart. Setting SIH_MASS changes the true mass
/// (PX4 SIH's name; SIH_T_MAX is the plant's maximum thrust per rotor, a quarter of
/// `vehicle.max_thrust_n`, read-only here).
pub fn set(name: &str, wire: f32, v: &mut Vehicle, sim: &mut Sim) -> Result<usize, ParamError> {
    let i = index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
    // PX4 reads integers bytewise; a sender that casts (4 -> 4.0) is understood
    // too, since a cast small integer is a huge bytewise one.
    let bytewise = wire.to_bits() as i32;
    let as_int = if (-1_000_000..=1_000_000).contains(&bytewise) || wire.fract() != 0.0 {
        bytewise
    } else {
        wire as i32
    };
    let f = wire as f64;
    let p = &mut v.params;
    let positive = |n: &'static str| {
        if f.is_finite() && f > 0.0 {
            Ok(f)
        } else {
            Err(ParamError::Range(n))
        }
    };
    match NAMES[i] {
        "MAV_SYS_ID" => {
            if !(1..=254).contains(&as_int) {
                return Err(ParamError::Range("MAV_SYS_ID"));
            }
            p.mav_sys_id = as_int;
        }
        "MPC_THR_HOVER" => {
            if !(f > 0.05 && f < 0.95) {
                return Err(ParamError::Range("MPC_THR_HOVER"));
            }
            p.mpc_thr_hover = f;
        }
        "COM_OF_LOSS_T" => p.com_of_loss_t_s = positive("COM_OF_LOSS_T")?,
        "COM_OBL_RC_ACT" => {
            if !(0..=7).contains(&as_int) {
                return Err(ParamError::Range("COM_OBL_RC_ACT"));
            }
            p.com_obl_rc_act = as_int;
        }
        "COM_FAIL_ACT_T" => {
            if !(f.is_finite() && (0.0..=25.0).contains(&f)) {
                return Err(ParamError::Range("COM_FAIL_ACT_T"));
            }
            p.com_fail_act_t_s = f;
        }
        "COM_DISARM_LAND" => p.com_disarm_land_s = positive("COM_DISARM_LAND")?,
        "COM_DISARM_PRFLT" => p.com_disarm_prflt_s = positive("COM_DISARM_PRFLT")?,
        "MIS_TAKEOFF_ALT" => p.mis_takeoff_alt_m = positive("MIS_TAKEOFF_ALT")?,
        "MPC_LAND_SPEED" => p.mpc_land_speed_mps = positive("MPC_LAND_SPEED")?,
        "SIH_MASS" => {
            let m = positive("SIH_MASS")?;
            if m * sim.scenario().vehicle.gravity_mps2 >= sim.max_thrust_n() {
                return Err(ParamError::Range("SIH_MASS"));
            }
            sim.set_mass_kg(m);
        }
        "SIH_T_MAX" => return Err(ParamError::ReadOnly("SIH_T_MAX")),
        // the plant's thrust curve is physics, not a tuning knob here
        "THR_MDL_FAC" => return Err(ParamError::ReadOnly("THR_MDL_FAC")),
        _ => return Err(ParamError::Unknown(name.to_string())),
    }
    Ok(i)
}
