//! PX4 behaviour, sans-IO and on exact simulation time: the offboard entry
//! rule, the loss failsafe per COM_OBL_RC_ACT, auto-disarm, parameters.

#![allow(deprecated)]

use irl_sitl::endpoint::Endpoint;
use irl_sitl::params;
use irl_sitl::vehicle::Mode;
use irl_sitl::Scenario;
use mavlink::dialects::common::*;
use mavlink::MavHeader;

const H: MavHeader = MavHeader {
    system_id: 1,
    component_id: 191,
    sequence: 0,
};

fn endpoint(yaml: &str) -> Endpoint {
    Endpoint::new(&Scenario::from_yaml_str(yaml).unwrap(), 0, 1)
}

fn airborne() -> Endpoint {
    endpoint("initial: {airborne: true, position_ned_m: [0, 0, -5]}\n")
}

fn run_ms(e: &mut Endpoint, ms: u64) {
    for _ in 0..ms {
        e.advance();
        e.publish_due();
    }
}

fn setpoint(e: &mut Endpoint, thrust: f32) {
    let t = (e.sim().time_us() / 1000) as u32;
    e.handle(
        0,
        &H,
        &MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: t,
            q: [1.0, 0.0, 0.0, 0.0],
            thrust,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ..Default::default()
        }),
    );
}

/// Stream setpoints every `period_ms` for `ms`.
fn stream(e: &mut Endpoint, ms: u64, period_ms: u64, thrust: f32) {
    for k in 0..ms {
        if k % period_ms == 0 {
            setpoint(e, thrust);
        }
        e.advance();
        e.publish_due();
    }
}

/// Send a command, return the ACK result.
fn command(e: &mut Endpoint, command: MavCmd, p: [f32; 7]) -> MavResult {
    let _ = e.take_out().count();
    e.handle(
        0,
        &H,
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    e.take_out()
        .find_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
            _ => None,
        })
        .expect("ack")
}

fn offboard(e: &mut Endpoint) -> MavResult {
    command(
        e,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
}

fn texts(e: &mut Endpoint) -> Vec<String> {
    e.take_out()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect()
}

#[test]
fn offboard_entry_needs_a_setpoint_within_com_of_loss_t() {
    // armed (airborne): as measured on PX4 SIH, one fresh setpoint is enough,
    // a setpoint older than COM_OF_LOSS_T is not
    let mut e = airborne();
    let hover = e.sim().hover_thrust_norm() as f32;
    assert_eq!(offboard(&mut e), MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
    assert_eq!(e.mode(), Mode::AutoLoiter);
    setpoint(&mut e, hover);
    run_ms(&mut e, 1_010);
    assert_eq!(
        offboard(&mut e),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "1.01 s old > COM_OF_LOSS_T"
    );
    setpoint(&mut e, hover);
    run_ms(&mut e, 990);
    assert_eq!(offboard(&mut e), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(e.mode(), Mode::Offboard);

    // disarmed: PX4 accepts any mode, then refuses to arm without the signal
    // (and reports MAV_STATE_UNINIT, PREARM_CHECK unhealthy)
    let mut e = endpoint("name: ground\n");
    assert!(!e.sim().armed());
    assert_eq!(offboard(&mut e), MavResult::MAV_RESULT_ACCEPTED);
    let hb = match e.build(0).unwrap() {
        MavMessage::HEARTBEAT(h) => h,
        _ => unreachable!(),
    };
    assert_eq!(hb.system_status, MavState::MAV_STATE_UNINIT);
    assert_eq!(
        hb.base_mode.bits(),
        17,
        "OFFBOARD disarmed: custom + stabilize"
    );
    let arm = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        command(&mut e, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
    setpoint(&mut e, 0.0);
    assert_eq!(
        command(&mut e, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(e.mode(), Mode::Offboard);
    // POSCTL without RC: selectable, not armable
    let mut e = endpoint("name: ground\n");
    let r = command(
        &mut e,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        command(&mut e, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, arm),
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED
    );
}

fn into_offboard(e: &mut Endpoint) {
    let hover = e.sim().hover_thrust_norm() as f32;
    stream(e, 1100, 20, hover);
    setpoint(e, hover);
    assert_eq!(offboard(e), MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn offboard_loss_after_com_of_loss_t_holds_position_by_default() {
    let mut e = airborne();
    into_offboard(&mut e);
    let t_last = e.sim().time_us();
    let _ = texts(&mut e);
    run_ms(&mut e, 999);
    assert_eq!(e.mode(), Mode::Offboard, "before COM_OF_LOSS_T");
    run_ms(&mut e, 3);
    assert_eq!(e.mode(), Mode::Position);
    assert!(e.vehicle().failsafe());
    let t = texts(&mut e);
    assert!(
        t.iter()
            .any(|s| s.contains("offboard lost") && s.contains("Position")),
        "{t:?}"
    );
    assert!(e.sim().time_us() - t_last <= 1_002_000);
    // the hold keeps it up
    run_ms(&mut e, 3000);
    assert!((e.sim().truth().pos_ned_m[2] + 5.0).abs() < 0.3);
    // commanding a mode clears the failsafe
    assert_eq!(
        command(
            &mut e,
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(e.mode(), Mode::AutoLoiter);
    assert!(!e.vehicle().failsafe());
}

#[test]
fn com_obl_rc_act_land_lands_and_auto_disarms() {
    let mut e = endpoint("initial: {airborne: true, position_ned_m: [0, 0, -1]}\npx4: {com_obl_rc_act: 4, com_of_loss_t_s: 0.5}\n");
    into_offboard(&mut e);
    run_ms(&mut e, 600);
    assert_eq!(e.mode(), Mode::AutoLand);
    // 1 m at 0.7 m/s, then COM_DISARM_LAND 2 s
    let mut landed_at = None;
    for ms in 0..8000u64 {
        run_ms(&mut e, 1);
        if e.sim().landed() && landed_at.is_none() {
            landed_at = Some(ms);
        }
        if !e.sim().armed() {
            let l = landed_at.expect("disarmed before landing");
            assert!(
                (1900..=2100).contains(&(ms - l)),
                "disarmed {} ms after touchdown",
                ms - l
            );
            return;
        }
    }
    panic!("never disarmed");
}

#[test]
fn com_obl_rc_act_hold_loiters() {
    let mut e = endpoint(
        "initial: {airborne: true, position_ned_m: [0, 0, -3]}\npx4: {com_obl_rc_act: 5}\n",
    );
    into_offboard(&mut e);
    run_ms(&mut e, 1100);
    assert_eq!(e.mode(), Mode::AutoLoiter);
}

#[test]
fn armed_on_the_ground_without_takeoff_disarms_after_com_disarm_prflt() {
    let mut e = endpoint("px4: {com_disarm_prflt_s: 3}\n");
    assert_eq!(
        command(
            &mut e,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    run_ms(&mut e, 2990);
    assert!(e.sim().armed());
    run_ms(&mut e, 20);
    assert!(!e.sim().armed());
}

#[test]
fn heartbeat_encodes_px4_custom_modes() {
    let mut e = airborne();
    let hb = |e: &mut Endpoint| match e.build(0).unwrap() {
        MavMessage::HEARTBEAT(h) => h,
        _ => unreachable!(),
    };
    let h = hb(&mut e);
    assert_eq!(
        h.custom_mode,
        4 << 16 | 3 << 24,
        "AUTO.LOITER, as PX4 boots"
    );
    assert_eq!(
        h.base_mode.bits(),
        157,
        "armed + custom, auto, guided, stabilize"
    );
    assert_eq!(h.system_status, MavState::MAV_STATE_ACTIVE);
    command(
        &mut e,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(hb(&mut e).custom_mode, 4 << 16 | 3 << 24, "AUTO.LOITER");
    into_offboard(&mut e);
    assert_eq!(hb(&mut e).custom_mode, 393_216, "OFFBOARD");
    assert_eq!(
        hb(&mut e).base_mode.bits(),
        145,
        "armed + custom + stabilize"
    );
    // SET_MODE (#11) works too
    e.handle(
        0,
        &H,
        &MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: 4 << 16 | 6 << 24,
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        }),
    );
    assert_eq!(e.mode(), Mode::AutoLand);
    assert_eq!(hb(&mut e).custom_mode, 4 << 16 | 6 << 24);
}

#[test]
fn parameters_read_set_and_encode_integers_bytewise() {
    let mut e = airborne();
    let get = |e: &mut Endpoint, name: &str| {
        let _ = e.take_out().count();
        e.handle(
            0,
            &H,
            &MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            }),
        );
        e.take_out()
            .find_map(|(_, m)| match m {
                MavMessage::PARAM_VALUE(p) => Some(p),
                _ => None,
            })
            .expect("PARAM_VALUE")
    };
    let set = |e: &mut Endpoint, name: &str, value: f32, t: MavParamType| {
        e.handle(
            0,
            &H,
            &MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: t,
            }),
        );
    };
    let p = get(&mut e, "MPC_THR_HOVER");
    assert!((p.param_value as f64 - 1.121 * 9.8 / 22.0).abs() < 1e-6);
    assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    assert_eq!(p.param_count as usize, params::NAMES.len());
    let p = get(&mut e, "MAV_SYS_ID");
    assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(p.param_value.to_bits(), 1, "bytewise integer");
    // COM_OBL_RC_ACT set bytewise (QGC) and as a cast float (pymavlink default)
    set(
        &mut e,
        "COM_OBL_RC_ACT",
        f32::from_bits(4),
        MavParamType::MAV_PARAM_TYPE_INT32,
    );
    assert_eq!(e.vehicle().params.com_obl_rc_act, 4);
    set(
        &mut e,
        "COM_OBL_RC_ACT",
        5.0,
        MavParamType::MAV_PARAM_TYPE_INT32,
    );
    assert_eq!(e.vehicle().params.com_obl_rc_act, 5);
    set(
        &mut e,
        "COM_OF_LOSS_T",
        2.5,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    assert_eq!(e.vehicle().params.com_of_loss_t_s, 2.5);
    // SIH_MASS is the true mass, and setting it changes the plant
    assert!((get(&mut e, "SIH_MASS").param_value - 1.121).abs() < 1e-6);
    set(&mut e, "SIH_MASS", 1.4, MavParamType::MAV_PARAM_TYPE_REAL32);
    assert!((e.sim().mass_kg() - 1.4).abs() < 1e-6);
    // out of range and read-only are refused, with a STATUSTEXT
    let _ = e.take_out().count();
    set(
        &mut e,
        "SIH_MASS",
        50.0,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    set(
        &mut e,
        "SIH_T_MAX",
        50.0,
        MavParamType::MAV_PARAM_TYPE_REAL32,
    );
    assert_eq!(texts(&mut e).len(), 2);
    assert!((e.sim().mass_kg() - 1.4).abs() < 1e-6);
    assert_eq!(e.sim().max_thrust_n(), 22.0);
}

#[test]
fn attitude_ignored_and_throttle_ignored_masks() {
    let mut e = airborne();
    into_offboard(&mut e);
    let before = e.sim().attitude_target();
    e.handle(
        0,
        &H,
        &MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q: [f32::NAN; 4], // ignored by the mask
            body_yaw_rate: 0.5,
            thrust: 0.9,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
            ..Default::default()
        }),
    );
    let t = e.sim().attitude_target();
    assert_eq!(e.stats().rejected_setpoints, 0);
    assert_eq!(t.thrust_norm, before.thrust_norm, "throttle ignored");
    assert_eq!(t.body_rates_frd_radps, Some([0.0, 0.0, 0.5]));
    assert!(t.q_ned_frd.iter().all(|x| x.is_finite()));
}

#[test]
fn position_hold_rides_out_gusts_lag_noise_and_a_payload() {
    for name in ["realistic", "gusts", "payload"] {
        let mut sc = Scenario::from_file(format!(
            "{}/scenarios/{name}.yaml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        for ev in &mut sc.events {
            ev.at_s /= 10.0; // payload at 15 s, squall at 6-9 s
        }
        sc.initial.position_ned_m[2] = -5.0;
        let mut e = Endpoint::new(&sc, 2, 1);
        let start = e.sim().truth().pos_ned_m;
        let mut worst = 0.0f64;
        for k in 0..70_000u64 {
            e.advance();
            e.publish_due();
            let _ = e.take_out().count();
            if k > 2000 {
                let p = e.sim().truth().pos_ned_m;
                let err = ((p[0] - start[0]).powi(2)
                    + (p[1] - start[1]).powi(2)
                    + (p[2] - start[2]).powi(2))
                .sqrt();
                worst = worst.max(err);
            }
        }
        assert_eq!(e.mode(), Mode::AutoLoiter);
        assert!(!e.sim().landed(), "{name}: fell");
        // transients: the squall, the 30% payload step (a 2.9 m/s^2 sag before the integrator)
        let limit = if name == "realistic" { 0.5 } else { 2.0 };
        println!("{name}: worst hold error {worst:.3} m");
        assert!(worst < limit, "{name}: hold error up to {worst:.2} m");
        if name == "payload" {
            // the vertical integrator has absorbed the 30% heavier vehicle
            let dz = e.sim().truth().pos_ned_m[2] - start[2];
            assert!(
                dz.abs() < 0.05,
                "payload: {dz:.3} m below the hold altitude at the end"
            );
        }
    }
}

#[test]
fn odometry_velocity_is_body_frd_and_local_position_is_ned() {
    // heading east, nose down: flies east; forward (body x) in ODOMETRY, east (y) in LOCAL_POSITION_NED
    let mut e = endpoint(
        "initial: {airborne: true, position_ned_m: [0, 0, -20], yaw_rad: 1.5707963267948966}\n",
    );
    into_offboard(&mut e);
    let hover = e.sim().hover_thrust_norm();
    let q = nalgebra::UnitQuaternion::from_euler_angles(0.0, -0.1, std::f64::consts::FRAC_PI_2);
    for _ in 0..2000 {
        let t = (e.sim().time_us() / 1000) as u32;
        e.handle(
            0,
            &H,
            &MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                time_boot_ms: t,
                q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
                thrust: (hover / 0.1f64.cos()) as f32,
                type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
                ..Default::default()
            }),
        );
        e.advance();
    }
    let Some(MavMessage::ODOMETRY(o)) = e.build(331) else {
        panic!()
    };
    let Some(MavMessage::LOCAL_POSITION_NED(l)) = e.build(32) else {
        panic!()
    };
    assert!(
        l.vy > 1.0 && l.vx.abs() < 0.05,
        "NED velocity {} {} {}",
        l.vx,
        l.vy,
        l.vz
    );
    assert!(l.y > 0.5 && l.x.abs() < 0.05);
    // body FRD: forward = |v| cos(pitch); nose down tilts body z backwards, so the
    // level velocity has a body-z component of -|v| sin(0.1)
    let speed = (l.vx * l.vx + l.vy * l.vy + l.vz * l.vz).sqrt();
    assert!(
        (o.vx - speed * 0.1f32.cos()).abs() < 0.02,
        "body vx {}",
        o.vx
    );
    assert!(o.vy.abs() < 0.02, "body vy {}", o.vy);
    assert!(
        (o.vz + speed * 0.1f32.sin()).abs() < 0.02,
        "body vz {}",
        o.vz
    );
    assert_eq!((o.x, o.y, o.z), (l.x, l.y, l.z));
    assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_NED);
    assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
}

#[test]
fn global_position_is_home_plus_the_local_offset() {
    // 1/1000 degree of latitude north of home = 111.19 m on a 6371 km sphere
    let north_m = 6_371_000.0f64 * 1e-3f64.to_radians();
    let yaml = format!(
        "home: {{lat_deg: 47.0, lon_deg: 8.0, alt_m: 400}}\ninitial: {{airborne: true, position_ned_m: [{north_m}, 0, -10]}}\n"
    );
    let mut e = endpoint(&yaml);
    let Some(MavMessage::GLOBAL_POSITION_INT(g)) = e.build(33) else {
        panic!()
    };
    assert_eq!(g.lat, 470_010_000);
    assert_eq!(g.lon, 80_000_000);
    assert_eq!(g.alt, 410_000, "mm AMSL");
    assert_eq!(g.relative_alt, 10_000, "mm above home");
    assert_eq!(
        command(
            &mut e,
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(
        command(
            &mut e,
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [9999.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        ),
        MavResult::MAV_RESULT_DENIED
    );
}

/// A SET_POSITION_TARGET_LOCAL_NED; `None` fields are masked out.
#[allow(clippy::too_many_arguments)]
fn local_target(
    e: &mut Endpoint,
    frame: MavFrame,
    pos: [Option<f32>; 3],
    vel: [Option<f32>; 3],
    yaw: Option<f32>,
) {
    let mut mask = 0b1_1100_0000 | 2048; // no accelerations, no yaw rate
    for i in 0..3 {
        if pos[i].is_none() {
            mask |= 1 << i;
        }
        if vel[i].is_none() {
            mask |= 8 << i;
        }
    }
    if yaw.is_none() {
        mask |= 1024;
    }
    e.handle(
        0,
        &H,
        &MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: (e.sim().time_us() / 1000) as u32,
            x: pos[0].unwrap_or(f32::NAN),
            y: pos[1].unwrap_or(f32::NAN),
            z: pos[2].unwrap_or(f32::NAN),
            vx: vel[0].unwrap_or(0.0),
            vy: vel[1].unwrap_or(0.0),
            vz: vel[2].unwrap_or(0.0),
            yaw: yaw.unwrap_or(0.0),
            type_mask: PositionTargetTypemask::from_bits_retain(mask),
            target_system: 1,
            target_component: 1,
            coordinate_frame: frame,
            ..Default::default()
        }),
    );
}

#[test]
fn position_and_velocity_setpoints_are_flown_by_the_position_controller() {
    let mut e = airborne();
    let fly = |e: &mut Endpoint,
               ms: u64,
               frame: MavFrame,
               pos: [Option<f32>; 3],
               vel: [Option<f32>; 3],
               yaw: Option<f32>| {
        for k in 0..ms {
            if k % 50 == 0 {
                local_target(e, frame, pos, vel, yaw);
            }
            e.advance();
            e.publish_due();
        }
    };
    let vel_n = [Some(1.0), Some(0.0), Some(0.0)];
    local_target(
        &mut e,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [None; 3],
        vel_n,
        None,
    );
    assert_eq!(offboard(&mut e), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(e.stats().setpoints, 1);
    // velocity control: 1 m/s north, height held
    fly(
        &mut e,
        6000,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [None; 3],
        vel_n,
        None,
    );
    let m = e.sim().truth();
    assert!((m.vel_ned_mps[0] - 1.0).abs() < 0.05, "{m:?}");
    assert!(
        m.vel_ned_mps[1].abs() < 0.05 && (m.pos_ned_m[2] + 5.0).abs() < 0.2,
        "{m:?}"
    );
    assert!(m.pos_ned_m[0] > 2.5, "{m:?}");
    // position control, facing east
    let target = [Some(2.0), Some(3.0), Some(-6.0)];
    let east = Some(std::f32::consts::FRAC_PI_2);
    fly(
        &mut e,
        10_000,
        MavFrame::MAV_FRAME_LOCAL_NED,
        target,
        [None; 3],
        east,
    );
    let m = e.sim().truth();
    let err = ((m.pos_ned_m[0] - 2.0).powi(2)
        + (m.pos_ned_m[1] - 3.0).powi(2)
        + (m.pos_ned_m[2] + 6.0).powi(2))
    .sqrt();
    assert!(err < 0.05, "position error {err}: {m:?}");
    let q = m.q_ned_frd;
    let yaw = (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
    assert!(
        (yaw - std::f64::consts::FRAC_PI_2).abs() < 0.02,
        "yaw {yaw}"
    );
    // BODY_NED velocity: forward is east now
    let fwd = [Some(1.0), Some(0.0), Some(0.0)];
    fly(
        &mut e,
        3000,
        MavFrame::MAV_FRAME_BODY_NED,
        [None; 3],
        fwd,
        None,
    );
    let m = e.sim().truth();
    assert!(
        (m.vel_ned_mps[1] - 1.0).abs() < 0.1 && m.vel_ned_mps[0].abs() < 0.1,
        "{m:?}"
    );
    // setpoint loss: the same failsafe as for attitude setpoints
    run_ms(&mut e, 1_100);
    assert_eq!(e.mode(), Mode::Position);
    assert!(e.vehicle().failsafe());
    // nothing given at all is refused
    local_target(
        &mut e,
        MavFrame::MAV_FRAME_LOCAL_NED,
        [None; 3],
        [None; 3],
        None,
    );
    assert_eq!(e.stats().rejected_setpoints, 1);
}
