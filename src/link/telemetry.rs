//! Outgoing telemetry: identity heartbeat, STATUSTEXT, NAMED_VALUE_FLOAT and
//! the `irl_w` DEBUG_FLOAT_ARRAY. Pure message builders; the daemon sends them.

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavSeverity, MavState, MavType, DEBUG_FLOAT_ARRAY_DATA,
    HEARTBEAT_DATA, NAMED_VALUE_FLOAT_DATA, STATUSTEXT_DATA,
};

/// Component id of the daemon: MAV_COMP_ID_ONBOARD_COMPUTER.
pub const COMPANION_COMPONENT_ID: u8 = 191;

/// Name of the DEBUG_FLOAT_ARRAY carrying the 24 weights.
pub const WEIGHTS_ARRAY_NAME: &str = "irl_w";
/// array_id of `irl_w`, so a GCS can tell it from other arrays.
pub const WEIGHTS_ARRAY_ID: u16 = 24;
/// Name of the DEBUG_FLOAT_ARRAY carrying the closed-form optimum for the
/// mass in use, in the order of `irl_w`.
pub const OPTIMUM_ARRAY_NAME: &str = "irl_wopt";
/// array_id of `irl_wopt`.
pub const OPTIMUM_ARRAY_ID: u16 = 25;

/// The companion's HEARTBEAT: ONBOARD_CONTROLLER, autopilot INVALID, base_mode 0.
pub fn heartbeat(status: MavState) -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: status,
        mavlink_version: 3,
    })
}

/// Bytes of text one STATUSTEXT holds.
const STATUSTEXT_LEN: usize = 50;

/// One STATUSTEXT chunk.
fn statustext_chunk(severity: MavSeverity, text: &str, id: u16, chunk_seq: u8) -> MavMessage {
    let mut bytes = [0u8; STATUSTEXT_LEN];
    bytes[..text.len()].copy_from_slice(text.as_bytes());
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: bytes.into(),
        id,
        chunk_seq,
    })
}

/// STATUSTEXT as MAVLink 2 sends a long text: up to 50 bytes in one
/// message with `id` 0; longer, in chunks of at most 50 bytes (cut on
/// character boundaries) sharing the non-zero `id`, `chunk_seq` counting
/// from 0, the last one ended by a NUL (an empty chunk when the text fills
/// the last one exactly). At most 255 chunks; the rest is cut.
pub fn statustexts(severity: MavSeverity, text: &str, id: u16) -> Vec<MavMessage> {
    if text.len() <= STATUSTEXT_LEN {
        return vec![statustext_chunk(severity, text, 0, 0)];
    }
    let id = id.max(1);
    let mut out = Vec::new();
    let mut rest = text;
    while !rest.is_empty() && out.len() < 255 {
        let chunk = truncate_utf8(rest, STATUSTEXT_LEN);
        out.push(statustext_chunk(severity, chunk, id, out.len() as u8));
        rest = &rest[chunk.len()..];
    }
    if text.len() % STATUSTEXT_LEN == 0 && out.len() < 256 && rest.is_empty() {
        out.push(statustext_chunk(severity, "", id, out.len() as u8));
    }
    out
}

/// NAMED_VALUE_FLOAT with a name of at most 10 characters.
pub fn named_value(time_boot_ms: u32, name: &str, value: f32) -> MavMessage {
    let mut bytes = [0u8; 10];
    let t = truncate_utf8(name, 10);
    bytes[..t.len()].copy_from_slice(t.as_bytes());
    MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
        time_boot_ms,
        value,
        name: bytes.into(),
    })
}

/// DEBUG_FLOAT_ARRAY `irl_w`: the 24 weights in the paper's order
/// (critic 9, actor x 5, y 5, z 5), the remaining 34 slots zero (MAVLink 2
/// cuts trailing zeros off the wire).
pub fn weights_array(time_usec: u64, weights: &[f64; 24]) -> MavMessage {
    float_array(time_usec, WEIGHTS_ARRAY_NAME, WEIGHTS_ARRAY_ID, weights)
}

/// DEBUG_FLOAT_ARRAY `irl_wopt`: the closed-form optimum for the mass in
/// use, laid out as `irl_w`.
pub fn optimum_array(time_usec: u64, weights: &[f64; 24]) -> MavMessage {
    float_array(time_usec, OPTIMUM_ARRAY_NAME, OPTIMUM_ARRAY_ID, weights)
}

fn float_array(time_usec: u64, name: &str, array_id: u16, values: &[f64; 24]) -> MavMessage {
    let mut data = [0f32; 58];
    for (d, w) in data.iter_mut().zip(values.iter()) {
        *d = *w as f32;
    }
    let mut bytes = [0u8; 10];
    let t = truncate_utf8(name, 10);
    bytes[..t.len()].copy_from_slice(t.as_bytes());
    MavMessage::DEBUG_FLOAT_ARRAY(DEBUG_FLOAT_ARRAY_DATA {
        time_usec,
        array_id,
        name: bytes.into(),
        data,
    })
}

/// POSITION_TARGET_LOCAL_NED as PX4 publishes its own: the reference the
/// controller tracks (position, velocity, acceleration, NED; yaw and yaw
/// rate not given).
pub fn position_target(time_boot_ms: u32, pva_ned: &[[f64; 3]; 3]) -> MavMessage {
    use mavlink::dialects::common::{
        MavFrame, PositionTargetTypemask, POSITION_TARGET_LOCAL_NED_DATA,
    };
    let [p, v, a] = pva_ned.map(|x| x.map(|c| c as f32));
    MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        x: p[0],
        y: p[1],
        z: p[2],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        afx: a[0],
        afy: a[1],
        afz: a[2],
        yaw: 0.0,
        yaw_rate: 0.0,
    })
}

/// POSITION_TARGET_GLOBAL_INT as PX4 publishes its own: the same reference
/// in latitude, longitude and altitude AMSL (MAV_FRAME_GLOBAL), placed
/// with the vehicle's local origin, for a ground station's map.
pub fn position_target_global(
    time_boot_ms: u32,
    origin: &crate::geo::GeoPoint,
    pva_ned: &[[f64; 3]; 3],
) -> MavMessage {
    use mavlink::dialects::common::{
        MavFrame, PositionTargetTypemask, POSITION_TARGET_GLOBAL_INT_DATA,
    };
    let at = origin.at_ned(&nalgebra::Vector3::from(pva_ned[0]));
    let [v, a] = [pva_ned[1], pva_ned[2]].map(|x| x.map(|c| c as f32));
    MavMessage::POSITION_TARGET_GLOBAL_INT(POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL,
        type_mask: PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        lat_int: (at.lat_deg * 1e7).round() as i32,
        lon_int: (at.lon_deg * 1e7).round() as i32,
        alt: at.alt_amsl_m as f32,
        vx: v[0],
        vy: v[1],
        vz: v[2],
        afx: a[0],
        afy: a[1],
        afz: a[2],
        yaw: 0.0,
        yaw_rate: 0.0,
    })
}

/// Text of a fixed-size MAVLink char array, up to the first NUL.
pub fn char_array_str(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

fn truncate_utf8(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heartbeat_is_a_companion_not_an_autopilot() {
        let MavMessage::HEARTBEAT(h) = heartbeat(MavState::MAV_STATE_ACTIVE) else {
            panic!()
        };
        assert_eq!(h.mavtype, MavType::MAV_TYPE_ONBOARD_CONTROLLER);
        assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_INVALID);
        assert!(h.base_mode.is_empty(), "generated default would say ARMED");
    }

    fn chunks(text: &str) -> Vec<(u16, u8, String)> {
        statustexts(MavSeverity::MAV_SEVERITY_INFO, text, 7)
            .into_iter()
            .map(|m| match m {
                MavMessage::STATUSTEXT(s) => (s.id, s.chunk_seq, char_array_str(&s.text[..])),
                _ => panic!(),
            })
            .collect()
    }

    #[test]
    fn long_statustexts_go_in_chunks_that_reassemble() {
        assert_eq!(chunks("short"), vec![(0, 0, "short".to_string())]);
        let gate = "IRL: gate refused: axis 0: linearised gains (0.6442, -1.0948) not positive";
        let c = chunks(gate);
        assert_eq!(c.len(), 2);
        assert!(c
            .iter()
            .enumerate()
            .all(|(i, x)| x.0 == 7 && x.1 as usize == i));
        assert_eq!(c.iter().map(|x| x.2.as_str()).collect::<String>(), gate);
        // Cut on character boundaries: 80 bytes of 2-byte characters.
        let e = "é".repeat(40);
        let c = chunks(&e);
        assert_eq!(c[0].2, "é".repeat(25));
        assert_eq!(c.iter().map(|x| x.2.as_str()).collect::<String>(), e);
        // Exactly 100 bytes: a third, empty chunk carries the end.
        let c = chunks(&"x".repeat(100));
        assert_eq!(c.len(), 3);
        assert_eq!(c[2], (7, 2, String::new()));
    }

    #[test]
    fn weights_array_keeps_paper_order() {
        let mut w = [0.0; 24];
        for (i, x) in w.iter_mut().enumerate() {
            *x = i as f64 + 0.5;
        }
        let MavMessage::DEBUG_FLOAT_ARRAY(d) = weights_array(7, &w) else {
            panic!()
        };
        assert_eq!(char_array_str(&d.name[..]), "irl_w");
        assert_eq!(d.data[0], 0.5);
        assert_eq!(d.data[23], 23.5);
        assert_eq!(d.data[24], 0.0);
        let MavMessage::NAMED_VALUE_FLOAT(n) = named_value(3, "bellman_residual", 1.5) else {
            panic!()
        };
        assert_eq!(char_array_str(&n.name[..]), "bellman_re");
    }
}
