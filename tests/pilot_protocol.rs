//! The daemon's protocol against a scripted PX4 stand-in, on a fake clock:
//! the [`Pilot`] and the sans-IO [`FakePx4`] exchange messages directly,
//! time advances 1 ms per step, nothing sleeps and nothing depends on the
//! machine's load, so every bound here is exact. The socket-level tests
//! that remain are in `daemon_protocol.rs`; the closed loop in `daemon_sitl.rs`.

use std::collections::HashSet;
use std::sync::Arc;
use std::time::Duration;

use irl_pilot::bench::FakePx4;
use irl_pilot::config::{Anchor, Config, HoverThrustSource, ReferenceConfig};
use irl_pilot::failsafe::TriggerName;
use irl_pilot::learner::Learner;
use irl_pilot::link::profile::px4;
use irl_pilot::pilot::{Input, Outcome, Output, Pilot, PilotOptions};
use irl_pilot::record::{EventKind, FlightRecord};
use irl_testkit::{px4_flight as flight, Drive, Vehicle as _};
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, MavType};
use mavlink::MavHeader;

fn config() -> Config {
    let mut c = Config::default();
    c.controller.reference = ReferenceConfig::Hover {
        position_enu_m: [0.0, 0.0, 0.0],
        anchor: Anchor::Start,
    };
    c.link.telemetry_rate_hz = 20.0;
    c.mission.duration_s = 1000.0;
    c.mission.hover_thrust = HoverThrustSource::Vehicle;
    c
}

fn companion(sysid: u8) -> MavHeader {
    MavHeader {
        system_id: sysid as u32,
        component_id: 191,
        sequence: 0,
    }
}

/// A pilot and the stand-in on one fake clock, ticked every step.
type Flight = Drive<FakePx4>;

/// What these tests read of the PX4 stand-in.
trait Px4Flight {
    fn offboard(&self) -> bool;
    fn fly_into_offboard(&mut self);
    /// DO_SET_MODE commands at or after `t`: (time, main mode, result).
    fn mode_commands_after(&self, t: Duration) -> Vec<(Duration, f32, MavResult)>;
    /// A command from QGroundControl (255, 190) on the ground-station link;
    /// the result of its ACK.
    fn command(&mut self, cmd: MavCmd, p1: f32) -> Option<MavResult>;
    fn solves(&self) -> usize;
}

impl Px4Flight for Flight {
    fn offboard(&self) -> bool {
        px4::main_mode(self.vehicle.ctl.custom_mode) == px4::MAIN_OFFBOARD
    }

    fn fly_into_offboard(&mut self) {
        self.run_until("offboard", Duration::from_secs(10), |f| f.offboard());
    }

    fn mode_commands_after(&self, t: Duration) -> Vec<(Duration, f32, MavResult)> {
        self.vehicle
            .log
            .commands
            .iter()
            .filter(|c| c.0 >= t && c.1 == MavCmd::MAV_CMD_DO_SET_MODE)
            .map(|c| (c.0, c.2, c.3))
            .collect()
    }

    fn command(&mut self, cmd: MavCmd, p1: f32) -> Option<MavResult> {
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let n = self.gcs.len();
        self.input(Input::Gcs(&h, &gcs_command(cmd, p1, 191)));
        let acks: Vec<_> = self.gcs[n..]
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some(a.clone()),
                _ => None,
            })
            .collect();
        assert!(acks.len() <= 1, "{acks:?}");
        acks.first().map(|a| {
            assert_eq!(
                (a.command, a.target_system, a.target_component),
                (cmd, 255, 190)
            );
            a.result
        })
    }

    fn solves(&self) -> usize {
        self.solve_count
    }
}

#[test]
fn offboard_is_refused_before_the_stream_and_accepted_after() {
    let mut cfg = config();
    // Ask for offboard almost at once: the vehicle must refuse until the
    // stream has run for 0.9 s, and the pilot must keep streaming and retry.
    cfg.mission.stream_before_offboard_s = 0.02;
    let mut f = flight(cfg);
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(500));
    f.inject(1, 1, &FakePx4::timesync_request());
    f.run_for(Duration::from_millis(300));
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);

    let log = &f.vehicle.log;
    let modes: Vec<_> = log
        .commands
        .iter()
        .filter(|c| c.1 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == px4::MAIN_OFFBOARD as f32)
        .collect();
    assert_eq!(
        modes[0].3,
        MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
        "first request comes before 0.9 s of stream: {modes:?}"
    );
    let accepted = modes
        .iter()
        .find(|c| c.3 == MavResult::MAV_RESULT_ACCEPTED)
        .expect("accepted after the stream");
    let first_sp = log.setpoints[0].0;
    let wait = accepted.0 - first_sp;
    // Refused until 0.9 s, retried every 0.3 s: accepted at 0.9-1.2 s.
    assert!(
        wait > Duration::from_millis(900) && wait <= Duration::from_millis(1230),
        "{wait:?}"
    );
    // The stream never paused during the handshake: one setpoint per state.
    let before: Vec<_> = log.setpoints.iter().filter(|s| s.0 <= accepted.0).collect();
    for w in before.windows(2) {
        assert!(
            w[1].0 - w[0].0 <= Duration::from_millis(10),
            "{:?}",
            w[1].0 - w[0].0
        );
    }
    // Streams at the configured rate: ODOMETRY at 100 Hz = 10000 us.
    assert!(log
        .commands
        .iter()
        .any(|c| c.1 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.2 == 10_000.0));
    // Hand back to hold at shutdown: AUTO (4) / LOITER (3).
    let last = log
        .commands
        .iter()
        .rev()
        .find(|c| c.1 == MavCmd::MAV_CMD_DO_SET_MODE)
        .unwrap();
    assert_eq!(last.2, px4::MAIN_AUTO as f32);
    assert_eq!(px4::sub_mode(f.vehicle.ctl.custom_mode), px4::SUB_LOITER);
    // Identity: ONBOARD_CONTROLLER, component 191, the vehicle's sysid.
    assert!(!log.heartbeats.is_empty());
    assert!(log
        .heartbeats
        .iter()
        .all(|h| *h == (1, 191, MavType::MAV_TYPE_ONBOARD_CONTROLLER)));
    for want in ["OFFBOARD accepted", "hand back", "MPC_THR_HOVER 0.420"] {
        assert!(
            log.texts.iter().any(|t| t.contains(want)),
            "{want}: {:?}",
            log.texts
        );
    }
    for n in ["irl_phase", "irl_iter", "irl_resid", "irl_cost", "irl_mass"] {
        assert!(log.named_values.iter().any(|v| v == n), "{n} missing");
    }
    assert!(log.arrays.iter().any(|a| a == "irl_w"));
    assert_eq!(log.timesync_answers, 1);
    // Every setpoint answers a state the vehicle sent, stamped with its time.
    assert_eq!(log.rtt_us.len(), log.setpoints.len());
    assert!(log.rtt_us.iter().all(|&r| r == 0.0), "answered at once");
    // The final checkpoint and the records.
    assert_eq!(f.checkpoints.last().unwrap()["reason"], "shutdown");
    assert!(matches!(
        f.records.first(),
        Some(FlightRecord::Event {
            kind: EventKind::Start,
            ..
        })
    ));
    assert!(matches!(
        f.records.last(),
        Some(FlightRecord::Event {
            kind: EventKind::End,
            ..
        })
    ));
    assert_eq!(report.summary["flight"]["outcome"]["outcome"], "shutdown");
}

#[test]
fn offboard_loss_stops_setpoints_and_does_not_fight_the_pilot() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(300));
    // The pilot takes over (POSCTL).
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_POSCTL, 0);
    let t_switch = f.now();
    let (report, f) = f.end(Duration::from_secs(1));
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::OffboardLost
        }
    );
    let log = &f.vehicle.log;
    // Heartbeats come at 5 Hz: the next one ends the stream.
    let last_sp = log.setpoints.last().unwrap().0;
    assert!(
        last_sp <= t_switch + Duration::from_millis(200),
        "{last_sp:?}"
    );
    assert!(
        log.texts.iter().any(|t| t.contains("offboard lost")),
        "{:?}",
        log.texts
    );
    assert!(
        f.mode_commands_after(t_switch).is_empty(),
        "no mode command"
    );
    assert_eq!(f.checkpoints.last().unwrap()["reason"], "shutdown");
    assert!(f.checkpoints.iter().any(|c| c["reason"] == "offboard_lost"));
}

#[test]
fn stale_state_hands_back_after_exactly_its_timeout_and_stays_up() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(300));
    f.vehicle.ctl.odometry = false;
    let t_stop = f.now();
    let n_at_stop = f.vehicle.log.setpoints.len();
    f.run_until("hand-back", Duration::from_secs(2), |f| {
        !f.mode_commands_after(t_stop).is_empty()
    });
    let hand_back = f.mode_commands_after(t_stop)[0];
    assert_eq!(hand_back.1, px4::MAIN_AUTO as f32);
    // failsafe.state_timeout_s is 0.5 s after the last valid state (at most
    // one state period, 10 ms, before the stop).
    let delay = hand_back.0 - t_stop;
    assert!(
        delay >= Duration::from_millis(490) && delay <= Duration::from_millis(502),
        "{delay:?}"
    );
    // The daemon stays up (standby): the stream may come back.
    f.run_for(Duration::from_secs(5));
    assert!(!f.done(), "{:?}", f.pilot().outcome());
    assert_eq!(
        f.vehicle.log.setpoints.len(),
        n_at_stop,
        "no setpoint without a state"
    );
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t.contains("state stale")));
    assert!(f.vehicle.log.texts.iter().any(|t| t.contains("standby")));
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(report.status.failsafes, vec![TriggerName::StateStale]);
    assert_eq!(
        f.mode_commands_after(t_stop).len(),
        1,
        "no second mode command at the shutdown of a standby"
    );
}

#[test]
fn nan_states_get_no_setpoint_then_hand_back() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(200));
    let n0 = f.vehicle.log.setpoints.len();
    f.vehicle.ctl.nan_state = true;
    let (report, f) = f.end(Duration::from_secs(3));
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::InvalidState
        }
    );
    assert_eq!(
        f.vehicle.log.setpoints.len(),
        n0,
        "a NaN state was answered"
    );
    assert!(report.status.states_dropped >= 5);
}

#[test]
fn other_systems_and_components_are_ignored_and_counted() {
    let mut f = flight(config());
    f.fly_into_offboard();
    let far = FakePx4::odometry(900_000_000, [100.0, -50.0, -30.0], [15.0, 0.0, 0.0]);
    for _ in 0..50 {
        f.inject(2, 1, &far);
        f.inject(1, 197, &far); // a VIO companion of the vehicle
        f.step();
    }
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert!(
        report.status.failsafes.is_empty(),
        "{:?}",
        report.status.failsafes
    );
    assert_eq!(report.wrong_sysid, 50);
    // No setpoint answered the injected states, and none chased them.
    assert!(f
        .vehicle
        .log
        .setpoints
        .iter()
        .all(|s| s.1.time_boot_ms != 900_000));
    assert!(f.vehicle.log.setpoints.iter().all(|s| s.1.q[0] > 0.99));
}

#[test]
fn a_flood_of_strangers_does_not_hold_off_the_stale_check() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.vehicle.ctl.odometry = false;
    let t_stop = f.now();
    let far = FakePx4::odometry(5_000_000, [0.0, 0.0, -1.5], [0.0; 3]);
    let handed_back = |f: &Flight| {
        f.mode_commands_after(t_stop)
            .iter()
            .any(|c| c.1 == px4::MAIN_AUTO as f32)
    };
    while !handed_back(&f) {
        for _ in 0..100 {
            f.inject(2, 1, &far);
        }
        f.step();
        assert!(
            f.now() - t_stop < Duration::from_secs(2),
            "no failsafe under the flood"
        );
    }
    let (report, f) = f.stop();
    assert_eq!(report.status.failsafes, vec![TriggerName::StateStale]);
    let cmd = f
        .mode_commands_after(t_stop)
        .into_iter()
        .find(|c| c.1 == px4::MAIN_AUTO as f32)
        .unwrap();
    assert!(cmd.0 - t_stop <= Duration::from_millis(502));
    assert!(report.wrong_sysid > 10_000);
}

#[test]
fn tracking_error_beyond_the_bound_hands_back_while_streaming() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(200));
    // The vehicle is suddenly 6 m from its (hover) reference.
    f.vehicle.ctl.pos_ned_m = [6.0, 0.0, -1.5];
    let t_jump = f.now();
    let (report, f) = f.end(Duration::from_secs(3));
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::TrackingErrorSevere
        }
    );
    let cmd = f.mode_commands_after(t_jump)[0];
    assert_eq!(cmd.1, px4::MAIN_AUTO as f32);
    assert!(
        cmd.0 - t_jump <= Duration::from_millis(11),
        "next state fires it"
    );
    assert!(f.vehicle.log.texts.iter().any(|t| t.contains("track err")));
    // The stream runs on (level hold) through the hand-back command, so the
    // autopilot switches mode before it could see a stream loss, and stops
    // once the mode is confirmed by the next heartbeat (5 Hz).
    let after: Vec<_> = f
        .vehicle
        .log
        .setpoints
        .iter()
        .filter(|s| s.0 > cmd.0)
        .collect();
    assert!(
        !after.is_empty(),
        "setpoints stopped before the hand-back command"
    );
    for (t, sp) in &after {
        assert!(sp.q[0] > 0.99, "hold setpoints are level: {:?}", sp.q);
        assert!(
            *t <= cmd.0 + Duration::from_millis(200),
            "stream not stopped"
        );
    }
}

/// States not newer than the last one (reordered or
/// replayed frames) get no setpoint and do not hold off the stale failsafe.
#[test]
fn old_states_are_dropped_and_do_not_hold_off_the_stale_failsafe() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(300));
    f.vehicle.ctl.odometry = false;
    let t_stop = f.now();
    let base_us = FakePx4::time_us(t_stop) - 400_000;
    let mut i = 0;
    while f.mode_commands_after(t_stop).is_empty() {
        f.inject(
            1,
            1,
            &FakePx4::odometry(base_us + i * 1000, [0.0, 0.0, -1.5], [0.0; 3]),
        );
        i += 1;
        f.run_for(Duration::from_millis(10));
        assert!(i < 100, "no hand-back");
    }
    let (report, f) = f.stop();
    assert_eq!(report.status.failsafes, vec![TriggerName::StateStale]);
    assert!(f.mode_commands_after(t_stop)[0].0 - t_stop <= Duration::from_millis(502));
    assert!(
        f.vehicle.log.setpoints.iter().all(|s| s.0 <= t_stop),
        "answered old states"
    );
    assert!(
        report.status.states_dropped >= 40,
        "{}",
        report.status.states_dropped
    );
}

/// The vehicle clock starting again near zero in flight
/// (autopilot reboot) hands back.
#[test]
fn vehicle_clock_reset_hands_back() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(300));
    f.vehicle.ctl.odometry = false;
    let t_reset = f.now();
    let mut i = 0;
    while !f.done() {
        f.inject(
            1,
            1,
            &FakePx4::odometry(100_000 + i * 10_000, [0.0, 0.0, -1.5], [0.0; 3]),
        );
        i += 1;
        f.run_for(Duration::from_millis(10));
        assert!(i < 100, "still flying on a reset clock");
    }
    let (report, f) = f.finish();
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::ClockReset
        }
    );
    // The first state of the new clock fires it: the hand-back goes out at
    // once (the run ends when a heartbeat confirms the mode).
    let cmd = f.mode_commands_after(t_reset)[0];
    assert_eq!((cmd.0, cmd.1), (t_reset, px4::MAIN_AUTO as f32));
    assert!(f
        .vehicle
        .log
        .setpoints
        .iter()
        .all(|s| s.1.time_boot_ms >= 1000));
    assert!(f.vehicle.log.texts.iter().any(|t| t.contains("clock")));
}

/// Between the fallback and the hand-back bounds (3 m, with 2.5 m / 5 m):
/// the behaviour policy flies on, no mode command, the mission goes on.
#[test]
fn tracking_error_fallback_keeps_flying() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(200));
    f.vehicle.ctl.pos_ned_m = [3.0, 0.0, -1.5];
    let t_jump = f.now();
    f.run_for(Duration::from_secs(1));
    assert!(!f.done(), "the mission must go on after a fallback");
    let t_stop = f.now();
    let answered = f
        .vehicle
        .log
        .setpoints
        .iter()
        .filter(|s| s.0 > t_jump)
        .count();
    assert_eq!(answered, 100, "one setpoint per state for 1 s");
    assert!(f.mode_commands_after(t_jump).is_empty());
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(report.status.failsafes, vec![TriggerName::TrackingError]);
    assert!(
        f.mode_commands_after(t_stop).len() == 1,
        "the shutdown's hand-back"
    );
    assert!(f.vehicle.log.texts.iter().any(|t| t.contains("behaviour")));
    assert_eq!(report.summary["learned"]["phase"], "behaviour");
}

/// A vehicle that never reports its landed state is not
/// taken for airborne: the mission aborts and never asks for offboard.
#[test]
fn no_landed_state_aborts_instead_of_flying() {
    let mut cfg = config();
    cfg.mission.hover_thrust = HoverThrustSource::Config;
    let mut f = flight(cfg);
    f.vehicle.ctl.landed_state = false;
    let (report, f) = f.end(Duration::from_secs(15));
    match &report.outcome {
        Outcome::Aborted { reason } => assert!(reason.contains("landed state"), "{reason}"),
        o => panic!("flew without a landed state: {o:?}"),
    }
    assert!(f.mode_commands_after(Duration::ZERO).is_empty());
    assert_eq!(report.status.setpoints_sent, 0);
}

/// Any frame of the vehicle's autopilot proves it alive, not only its
/// heartbeat (at 30% loss the 1 Hz heartbeat alone once missed 3 s).
#[test]
fn heartbeats_missing_while_states_flow_is_not_vehicle_lost() {
    let mut cfg = config();
    cfg.link.heartbeat_timeout_s = 0.6;
    let mut f = flight(cfg);
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(200));
    f.vehicle.ctl.heartbeat = false;
    let n0 = f.vehicle.log.setpoints.len();
    f.run_for(Duration::from_secs(3));
    assert!(!f.done(), "{:?}", f.pilot().outcome());
    // 3 s of states at 100 Hz, every one answered.
    assert!(f.vehicle.log.setpoints.len() - n0 >= 299);
    let (report, f) = f.stop();
    assert!(report.status.failsafes.is_empty());
    assert!(!f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t.contains("heartbeat lost")));
}

/// Nothing at all heard (a cut link) for `heartbeat_timeout_s`, with a
/// longer stale-state timeout: the vehicle is lost.
#[test]
fn vehicle_silence_stops_setpoints() {
    let mut cfg = config();
    cfg.link.heartbeat_timeout_s = 0.6;
    cfg.failsafe.state_timeout_s = 2.0;
    let mut f = flight(cfg);
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(200));
    f.vehicle.ctl.link_cut = true;
    let t_off = f.now();
    let (report, f) = f.end(Duration::from_secs(2));
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::VehicleLost
        }
    );
    // The last frame came at most 10 ms before; lost 0.6 s after it.
    let (first, last) = (&f.vehicle.log, f.now());
    assert!(first.setpoints.last().unwrap().0 <= t_off);
    assert!(last >= t_off + Duration::from_millis(590), "{last:?}");
    assert!(last <= t_off + Duration::from_millis(601), "{last:?}");
}

/// Lost answers (COMMAND_ACK, PARAM_VALUE) are asked for again after
/// 500 ms: a lossy link in one direction delays the mission, nothing more.
#[test]
fn lost_answers_are_retried() {
    let mut f = flight(config());
    // The first stream request's ACK and the first hover-thrust read are lost.
    f.vehicle.ctl.drop_answers = 1;
    f.fly_into_offboard();
    let log = &f.vehicle.log;
    let intervals: Vec<_> = log
        .commands
        .iter()
        .filter(|c| c.1 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        .collect();
    assert_eq!(intervals.len(), 4, "3 streams, the first asked twice");
    assert_eq!(intervals[1].0 - intervals[0].0, Duration::from_millis(500));
    assert!(log.texts.iter().any(|t| t.contains("MPC_THR_HOVER 0.420")));
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
}

/// Deterministic: the same inputs at the same fake times give the same
/// flight, to the setpoint.
#[test]
fn the_pilot_is_deterministic() {
    let fly = || {
        let mut f = flight(config());
        f.fly_into_offboard();
        f.vehicle.ctl.pos_ned_m = [0.3, -0.2, -1.2];
        f.run_for(Duration::from_secs(2));
        let (_, f) = f.stop();
        f.vehicle
            .log
            .setpoints
            .iter()
            .map(|s| {
                (
                    s.0,
                    s.1.time_boot_ms,
                    s.1.q.map(f32::to_bits),
                    s.1.thrust.to_bits(),
                )
            })
            .collect::<Vec<_>>()
    };
    let a = fly();
    assert!(a.len() > 250);
    assert_eq!(a, fly());
    let distinct: HashSet<_> = a.iter().map(|s| s.3).collect();
    assert!(distinct.len() > 10, "the controller reacted to the offset");
}

/// A vehicle that refuses ODOMETRY (as ArduPilot does, and a PX4 could):
/// the state comes from LOCAL_POSITION_NED + ATTITUDE_QUATERNION joined on
/// their stamp, one setpoint per pair, and the switch is announced.
#[test]
fn refused_odometry_falls_back_to_local_position_and_attitude() {
    let mut f = flight(config());
    f.vehicle.ctl.no_odometry = true;
    f.fly_into_offboard();
    let n0 = f.vehicle.log.setpoints.len();
    f.run_for(Duration::from_secs(1));
    assert_eq!(
        f.vehicle.log.setpoints.len() - n0,
        100,
        "one setpoint per 100 Hz pair"
    );
    // Each answers the pair's stamp.
    assert_eq!(f.vehicle.log.rtt_us.len(), f.vehicle.log.setpoints.len());
    let asked: Vec<f32> = f
        .vehicle
        .log
        .commands
        .iter()
        .filter(|c| c.1 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
        .map(|c| c.2)
        .collect();
    assert!(
        asked.iter().all(|&us| us == 10_000.0 || us == 200_000.0),
        "{asked:?}"
    );
    assert!(
        f.vehicle
            .log
            .texts
            .iter()
            .any(|t| t
                == "IRL: ODOMETRY DENIED, state from LOCAL_POSITION_NED + ATTITUDE_QUATERNION"),
        "{:?}",
        f.vehicle.log.texts
    );
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(report.status.states_dropped, 0);
}

/// With the state source forced to ODOMETRY, a refusal is fatal, and the
/// abort says what is missing and what the vehicle answered.
#[test]
fn a_missing_state_stream_is_named_in_the_abort() {
    let mut cfg = config();
    cfg.link.state_source = irl_pilot::config::StateSourceConfig::Odometry;
    let mut f = flight(cfg);
    f.vehicle.ctl.no_odometry = true;
    let (report, _) = f.end(Duration::from_secs(15));
    match &report.outcome {
        Outcome::Aborted { reason } => assert_eq!(
            reason,
            "no state (ODOMETRY) in 5 s: interval requests ODOMETRY DENIED",
        ),
        o => panic!("{o:?}"),
    }
}

/// PX4 gets attitude, thrust and the yaw rate: roll and pitch rates are
/// masked (3), or PX4 publishes them as a second rate setpoint.
#[test]
fn px4_gets_the_yaw_rate_feed_forward_only() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_millis(100));
    assert!(f
        .vehicle
        .log
        .setpoints
        .iter()
        .all(|s| s.1.type_mask.bits() == 3));
    let mut cfg = config();
    cfg.link.body_rates = irl_pilot::config::BodyRatesConfig::All;
    let mut f = flight(cfg);
    f.fly_into_offboard();
    assert!(f
        .vehicle
        .log
        .setpoints
        .iter()
        .all(|s| s.1.type_mask.is_empty()));
}

/// A hold the vehicle refuses (no position estimate) becomes a landing.
#[test]
fn a_refused_hold_lands() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.vehicle.ctl.refuse_hold = true;
    f.step();
    let t = f.now();
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    let modes = f.mode_commands_after(t);
    assert_eq!(modes.len(), 2, "{modes:?}");
    assert_eq!(modes[0].2, MavResult::MAV_RESULT_DENIED);
    assert_eq!(modes[1].1, px4::MAIN_AUTO as f32);
    assert_eq!(px4::sub_mode(f.vehicle.ctl.custom_mode), px4::SUB_LAND);
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t.contains("hold refused, landing")));
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t.contains("hand back to Land accepted")));
}

/// A start-up announcement (a refused checkpoint) waits for the vehicle:
/// on a `udpin` link nothing can be sent before the vehicle has spoken.
#[test]
fn startup_announcements_wait_for_the_vehicle() {
    let cfg = Arc::new(config());
    let learner = Learner::new(&cfg.controller).unwrap();
    let opts = PilotOptions {
        resume_refused: Some("other parameters".into()),
        ..PilotOptions::default()
    };
    let mut pilot = Pilot::new(cfg, learner, opts);
    let texts = |p: &mut Pilot| {
        let mut v = Vec::new();
        while let Some(o) = p.poll_output() {
            if let Output::AllLinks(MavMessage::STATUSTEXT(s)) = o {
                v.push(irl_pilot::link::telemetry::char_array_str(&s.text[..]));
            }
        }
        v
    };
    pilot.handle(Duration::ZERO, Input::Tick);
    assert!(
        texts(&mut pilot).is_empty(),
        "sent before anyone could hear it"
    );
    let mut px4 = FakePx4::new(100.0);
    px4.on_message(
        Duration::ZERO,
        &companion(1),
        &MavMessage::HEARTBEAT(Default::default()),
    );
    let (h, m) = (1..=40)
        .flat_map(|k| px4.poll(Duration::from_millis(10 * k)))
        .find(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        .expect("a heartbeat within 0.4 s");
    pilot.handle(Duration::from_millis(200), Input::Vehicle(&h, &m));
    let said = texts(&mut pilot);
    assert_eq!(
        said[0], "IRL: checkpoint policy refused, learning",
        "{said:?}"
    );
}

/// A request that is never answered is tried 5 times, 500 ms apart, and
/// the give-up is announced; the mission goes on without it.
#[test]
fn an_unanswered_request_is_given_up_and_announced() {
    let mut cfg = config();
    // (`auto` would take the state from LOCAL_POSITION_NED instead.)
    cfg.link.state_source = irl_pilot::config::StateSourceConfig::Odometry;
    let mut f = flight(cfg);
    // The 5 answers to the first stream request (ODOMETRY, 331) are lost.
    f.vehicle.ctl.drop_answers = 5;
    f.fly_into_offboard();
    let log = &f.vehicle.log;
    let odom: Vec<_> = log
        .commands
        .iter()
        .filter(|c| c.1 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.2 == 10_000.0)
        .collect();
    // ODOMETRY 5 times, HIGHRES_IMU once (same interval, accepted).
    assert_eq!(odom.len(), 6, "{odom:?}");
    for w in odom[..5].windows(2) {
        assert_eq!(w[1].0 - w[0].0, Duration::from_millis(500));
    }
    assert!(
        log.texts
            .iter()
            .any(|t| t == "IRL: no answer to SET_MESSAGE_INTERVAL 331 (5 tries)"),
        "{:?}",
        log.texts
    );
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
}

fn offboard_requests_after(f: &Flight, t: Duration) -> usize {
    f.mode_commands_after(t)
        .iter()
        .filter(|c| c.1 == px4::MAIN_OFFBOARD as f32)
        .count()
}

/// Link cut 0.5 s, 2 s and 10 s mid-flight with `mission.reengage`: the
/// stale-state failsafe hands back (or the vehicle's own offboard loss
/// does, when the command cannot get through), the daemon waits, and when
/// the link returns it takes the vehicle again from AUTO.LOITER with the
/// same controller: learning carried on, reference where the vehicle is.
#[test]
fn a_cut_link_is_survived_and_reengaged() {
    for cut_ms in [500u64, 2000, 10_000] {
        let mut cfg = config();
        cfg.mission.reengage = true;
        let mut f = flight(cfg);
        f.fly_into_offboard();
        f.run_for(Duration::from_secs(3));
        let before = f.pilot().status().clone();
        assert!(before.learn.iteration > 0 || before.flight_time_s > 2.9);
        f.vehicle.ctl.link_cut = true;
        let t_cut = f.now();
        f.run_for(Duration::from_millis(cut_ms));
        // The vehicle is 3 m away when the link returns (beyond the
        // 2.5 m fallback bound, were the reference not moved to it).
        f.vehicle.ctl.pos_ned_m = [3.0, 0.0, -1.5];
        f.vehicle.ctl.link_cut = false;
        let t_back = f.now();
        f.run_until("re-engaged", Duration::from_secs(10), |f| {
            f.offboard() && f.vehicle.log.texts.iter().any(|t| t.contains("re-engaged"))
        });
        let took = f.now() - t_back;
        eprintln!("link cut {cut_ms} ms: re-engaged {took:?} after the link returned");
        // 10 states, the 1 s stream before offboard, the handshake (PX4
        // wants 0.9 s of stream), a hand-back first after a short cut.
        assert!(took <= Duration::from_millis(3500), "{cut_ms} ms: {took:?}");
        f.run_for(Duration::from_secs(2));
        let st = f.pilot().status().clone();
        assert!(!f.done());
        assert_eq!(st.failsafes, vec![TriggerName::StateStale], "{cut_ms}");
        assert!(st.learn.iteration >= before.learn.iteration);
        // Learning carried on: the flight time counts on from the first
        // engagement, the reference was moved to the vehicle (no fallback).
        assert!(st.flight_time_s > before.flight_time_s + 2.0);
        let (report, f) = f.stop();
        assert_eq!(report.outcome, Outcome::Shutdown, "{cut_ms}");
        assert!(
            report.status.failsafes.len() == 1,
            "{:?}",
            report.status.failsafes
        );
        assert!(offboard_requests_after(&f, t_cut) >= 1);
        let texts = &f.vehicle.log.texts;
        assert!(texts.iter().any(|t| t.contains("re-engaging")), "{texts:?}");
    }
}

/// Without `mission.reengage` the daemon stays up after the stale-state
/// hand-back but never asks for offboard again.
#[test]
fn without_reengage_the_standby_never_takes_the_vehicle() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_secs(1));
    f.vehicle.ctl.link_cut = true;
    let t_cut = f.now();
    f.run_for(Duration::from_secs(2));
    f.vehicle.ctl.link_cut = false;
    f.run_for(Duration::from_secs(5));
    assert!(!f.done());
    assert_eq!(offboard_requests_after(&f, t_cut), 0);
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t == "IRL: state back, not re-engaging (reengage off)"));
    assert_eq!(
        px4::sub_mode(f.vehicle.ctl.custom_mode),
        px4::SUB_LOITER,
        "left in the hold"
    );
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
}

/// A mode the pilot chose while the daemon was in standby is never
/// overridden, even with `mission.reengage`.
#[test]
fn a_mode_the_pilot_chose_is_never_overridden() {
    let mut cfg = config();
    cfg.mission.reengage = true;
    let mut f = flight(cfg);
    f.fly_into_offboard();
    f.run_for(Duration::from_secs(1));
    // State stream stops (heartbeats still flow): hand-back to LOITER.
    f.vehicle.ctl.odometry = false;
    let t_stop = f.now();
    f.run_for(Duration::from_secs(2));
    assert_eq!(px4::sub_mode(f.vehicle.ctl.custom_mode), px4::SUB_LOITER);
    // The pilot switches to POSCTL, then back to LOITER on the radio.
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_POSCTL, 0);
    f.run_for(Duration::from_millis(500));
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_AUTO, px4::SUB_LOITER);
    f.vehicle.ctl.odometry = true;
    f.run_for(Duration::from_secs(5));
    assert_eq!(offboard_requests_after(&f, t_stop), 0);
    assert_eq!(f.mode_commands_after(t_stop).len(), 1, "the hand-back only");
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t == "IRL: state back, not re-engaging (mode changed)"));
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert_eq!(f.mode_commands_after(t_stop).len(), 1);
}

/// `engage: pilot`: the daemon commands no mode; hold setpoints stream
/// while airborne; it flies while the pilot has OFFBOARD and holds when
/// the pilot switches away, three times, learning carried over.
#[test]
fn the_pilot_engages_and_disengages_from_the_radio() {
    let mut cfg = config();
    cfg.mission.engage = irl_pilot::config::Engage::Pilot;
    let mut f = flight(cfg);
    f.run_until("hold stream", Duration::from_secs(10), |f| {
        f.vehicle.log.setpoints.len() > 100
    });
    assert!(f.pilot().status().fly_since_us.is_none(), "not flying yet");
    let hover = f.vehicle.log.setpoints.last().unwrap().1.thrust;
    assert!(
        (hover - 0.42).abs() < 1e-6,
        "hold at the hover thrust: {hover}"
    );
    let mut flown = 0.0;
    let mut iterations = 0;
    for round in 0..3 {
        f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_OFFBOARD, 0);
        f.run_for(Duration::from_secs(3));
        let st = f.pilot().status().clone();
        assert!(st.fly_since_us.is_some(), "round {round}");
        assert!(st.flight_time_s > flown, "round {round}: flying");
        assert!(st.learn.iteration >= iterations, "learning kept");
        (flown, iterations) = (st.flight_time_s, st.learn.iteration);
        f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_POSCTL, 0);
        f.run_for(Duration::from_millis(500));
        let n = f.vehicle.log.setpoints.len();
        f.run_for(Duration::from_secs(1));
        // Hold setpoints stream on (so the pilot can switch back).
        let holds = &f.vehicle.log.setpoints[n..];
        assert!(holds.len() >= 99, "round {round}: {}", holds.len());
        // Level, at one thrust (the hover thrust at the mass estimate).
        assert!(holds
            .iter()
            .all(|s| s.1.thrust == holds[0].1.thrust && s.1.q[0] > 0.999));
        assert_eq!(f.pilot().status().learn.iteration, iterations);
    }
    let texts = &f.vehicle.log.texts;
    assert_eq!(
        texts.iter().filter(|t| t.contains("by pilot")).count(),
        3,
        "{texts:?}"
    );
    assert_eq!(
        texts
            .iter()
            .filter(|t| t.contains("pilot took over"))
            .count(),
        3
    );
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert!(report.status.failsafes.is_empty());
    assert!(
        f.mode_commands_after(Duration::ZERO).is_empty(),
        "a mode command with engage: pilot"
    );
}

/// One plausible ODOMETRY stamped 1000 s ahead (a spoof, a corrupt frame
/// with a good CRC) is not believed: no clock-reset hand-back, no setpoint
/// for it, the flight time stays the real one.
#[test]
fn a_state_far_in_the_future_is_not_believed() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.run_for(Duration::from_secs(1));
    let t_us = FakePx4::time_us(f.now()) + 1_000_000_000;
    let n0 = f.vehicle.log.setpoints.len();
    f.inject(1, 1, &FakePx4::odometry(t_us, [0.0, 0.0, -1.5], [0.0; 3]));
    assert_eq!(
        f.vehicle.log.setpoints.len(),
        n0,
        "answered the future state"
    );
    f.run_for(Duration::from_secs(2));
    let st = f.pilot().status().clone();
    assert!(st.failsafes.is_empty(), "{:?}", st.failsafes);
    assert!(st.flight_time_s < 3.1, "{}", st.flight_time_s);
    assert!(f.vehicle.log.setpoints.len() - n0 >= 199);
    // A real jump of the vehicle's clock (here 5 s) is believed on the third
    // state: two states get no setpoint, then the flight goes on.
    f.vehicle.ctl.time_offset_us = 5_000_000;
    let n1 = f.vehicle.log.setpoints.len();
    f.run_for(Duration::from_millis(100));
    let n = f.vehicle.log.setpoints.len() - n1;
    assert!((8..=9).contains(&n), "{n}");
    let (report, _) = f.stop();
    assert!(report.status.failsafes.is_empty());
    assert_eq!(report.outcome, Outcome::Shutdown);
}

fn gcs_command(cmd: MavCmd, p1: f32, comp: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
        command: cmd,
        param1: p1,
        target_system: 1,
        target_component: comp,
        ..Default::default()
    })
}

/// The documented command set on the ground-station link: every command to
/// component 191 is acked with what it did.
#[test]
fn ground_station_commands_are_acked_and_obeyed() {
    let mut f = flight(config());
    f.run_until("vehicle", Duration::from_secs(1), |f| {
        f.pilot().status().vehicle.is_some()
    });
    use MavResult::*;
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_1, 0.0),
        Some(MAV_RESULT_TEMPORARILY_REJECTED),
        "not flying yet"
    );
    f.fly_into_offboard();
    f.run_for(Duration::from_secs(1));
    // Not ours (the autopilot's component): no answer from us.
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let n = f.gcs.len();
    f.input(Input::Gcs(&h, &gcs_command(MavCmd::MAV_CMD_USER_1, 0.0, 1)));
    assert_eq!(f.gcs.len(), n);
    assert_eq!(
        f.command(MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0),
        Some(MAV_RESULT_UNSUPPORTED)
    );
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_3, 7.0),
        Some(MAV_RESULT_DENIED)
    );
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_2, 9.0),
        Some(MAV_RESULT_DENIED)
    );
    // Re-learn now.
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_1, 0.0),
        Some(MAV_RESULT_ACCEPTED)
    );
    assert!(f.records.iter().any(|r| matches!(
        r,
        FlightRecord::Event { text, .. } if text.contains("re-learning (ground station)")
    )));
    // Pause: no learning record (a solve) for 3 s; resume: solves again.
    // (`learner.min_data_s` 3 s of new data, then a solve every second.)
    f.run_for(Duration::from_secs(5));
    assert!(f.solves() > 0, "the fake flight learns");
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_3, 1.0),
        Some(MAV_RESULT_ACCEPTED)
    );
    let n = f.solves();
    f.run_for(Duration::from_secs(3));
    assert_eq!(f.solves(), n, "solved while paused");
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_3, 0.0),
        Some(MAV_RESULT_ACCEPTED)
    );
    f.run_for(Duration::from_secs(3));
    assert!(f.solves() > n, "no solve after resume");
    // Hand back to land, commanded: the run ends `commanded`.
    let t = f.now();
    assert_eq!(
        f.command(MavCmd::MAV_CMD_USER_2, 2.0),
        Some(MAV_RESULT_ACCEPTED)
    );
    let (report, f) = f.end(Duration::from_secs(3));
    assert_eq!(report.outcome, Outcome::Commanded);
    let cmd = f.mode_commands_after(t)[0];
    assert_eq!(cmd.1, px4::MAIN_AUTO as f32);
    assert_eq!(px4::sub_mode(f.vehicle.ctl.custom_mode), px4::SUB_LAND);
}

/// A command to us forwarded on the vehicle link is answered there.
#[test]
fn a_command_on_the_vehicle_link_is_acked_there() {
    let mut f = flight(config());
    f.fly_into_offboard();
    f.inject(255, 190, &gcs_command(MavCmd::MAV_CMD_USER_3, 1.0, 191));
    f.inject(
        255,
        190,
        &gcs_command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 191),
    );
    assert_eq!(
        f.vehicle.log.acks,
        vec![
            (MavCmd::MAV_CMD_USER_3, MavResult::MAV_RESULT_ACCEPTED),
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_UNSUPPORTED
            )
        ]
    );
    assert!(f.gcs.is_empty());
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
}

/// `engage: pilot`: a cut link stops the setpoints (no mode command); the
/// stream starts again when the states return, and the run ends
/// `vehicle_lost` only after `mission.vehicle_timeout_s` of silence.
#[test]
fn engaged_by_the_pilot_a_cut_link_stops_and_resumes_the_stream() {
    let mut cfg = config();
    cfg.mission.engage = irl_pilot::config::Engage::Pilot;
    cfg.mission.vehicle_timeout_s = 5.0;
    let mut f = flight(cfg);
    f.run_until("hold stream", Duration::from_secs(10), |f| {
        f.vehicle.log.setpoints.len() > 100
    });
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_OFFBOARD, 0);
    f.run_for(Duration::from_secs(2));
    f.vehicle.ctl.link_cut = true;
    f.run_for(Duration::from_secs(3));
    f.vehicle.ctl.link_cut = false;
    // PX4 left OFFBOARD after 1 s without setpoints (AUTO.LOITER): hold.
    let n = f.vehicle.log.setpoints.len();
    f.run_for(Duration::from_secs(1));
    assert!(f.vehicle.log.setpoints.len() - n >= 85, "stream not back");
    assert!(f
        .vehicle
        .log
        .texts
        .iter()
        .any(|t| t == "IRL: state back, holding"));
    // The pilot engages again: flying.
    let flown = f.pilot().status().flight_time_s;
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_OFFBOARD, 0);
    f.run_for(Duration::from_secs(1));
    assert!(f.pilot().status().flight_time_s > flown + 0.9);
    // Silence for longer than vehicle_timeout_s ends the run.
    f.vehicle.ctl.link_cut = true;
    let t_cut = f.now();
    let (report, f) = f.end(Duration::from_secs(7));
    assert_eq!(
        report.outcome,
        Outcome::Failsafe {
            trigger: TriggerName::VehicleLost
        }
    );
    assert!(f.now() - t_cut >= Duration::from_secs(5));
    assert!(f.mode_commands_after(Duration::ZERO).is_empty());
    assert_eq!(
        report.status.failsafes,
        vec![TriggerName::StateStale, TriggerName::StateStale]
    );
}

/// The pilot's take-off as PX4 flies it (`arm_and_takeoff` off, the
/// daemon started on the ground): IN_AIR from the first centimetres, the
/// climb in AUTO.TAKEOFF at 0.5 m/s for 3 s, 2 s nearly still at the top
/// in AUTO.TAKEOFF (a motion-only criterion would take over here), 2 s
/// climbing on at 0.5 m/s in AUTO.LOITER (as PX4 SIH does: a mode-only
/// criterion would take over here), its 2 s tail at 0.2 m/s (slow, but
/// the altitude moves 0.2 m a second), 1 s flown sideways at 1.5 m/s,
/// then a hold that wanders at 0.45 m/s horizontally (SIH's noise) from
/// 10 s.
fn px4_takeoff_script(f: &mut Flight) {
    let t = f.now().as_secs_f64();
    let (mode, vel, z) = if t < 3.0 {
        (px4::SUB_TAKEOFF, [0.0, 0.0, -0.5], -0.5 * t)
    } else if t < 5.0 {
        (px4::SUB_TAKEOFF, [0.0, 0.0, -0.1], -1.5)
    } else if t < 7.0 {
        (px4::SUB_LOITER, [0.0, 0.0, -0.5], -1.5 - 0.5 * (t - 5.0))
    } else if t < 9.0 {
        (px4::SUB_LOITER, [0.0, 0.0, -0.2], -2.5 - 0.2 * (t - 7.0))
    } else if t < 10.0 {
        (px4::SUB_LOITER, [0.0, 1.5, 0.0], -2.9)
    } else {
        (px4::SUB_LOITER, [0.45, 0.0, 0.05], -2.9)
    };
    // Until the daemon has commanded a mode.
    if px4::main_mode(f.vehicle.ctl.custom_mode) == px4::MAIN_AUTO {
        f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_AUTO, mode);
    }
    f.vehicle.ctl.vel_ned_mps = vel;
    f.vehicle.ctl.pos_ned_m = [0.0, 0.0, z as f32];
}

fn takeoff_flight(timeout_s: f64) -> Flight {
    let mut cfg = config();
    cfg.mission.arm_and_takeoff = false;
    cfg.mission.takeoff_timeout_s = timeout_s;
    let mut f = flight(cfg);
    f.vehicle.ctl.custom_mode = px4::custom_mode(px4::MAIN_AUTO, px4::SUB_TAKEOFF);
    px4_takeoff_script(&mut f);
    f
}

/// `arm_and_takeoff` off, started before the pilot's take-off: no setpoint
/// and no mode command until the climb is over (out of AUTO.TAKEOFF, below
/// 0.3 m/s vertically and 1 m/s horizontally and the altitude within 0.1 m
/// for 1 s of vehicle time: from 10.0 s, so 11.0 s), announced; then the
/// 1 s hold stream and OFFBOARD.
#[test]
fn the_daemon_takes_over_only_after_the_pilots_takeoff() {
    let mut f = takeoff_flight(30.0);
    while !f.offboard() {
        assert!(f.now() < Duration::from_secs(15), "no offboard");
        f.step();
        px4_takeoff_script(&mut f);
    }
    let log = &f.vehicle.log;
    let first_sp = log.setpoints[0].0;
    assert!(
        first_sp >= Duration::from_millis(11000) && first_sp <= Duration::from_millis(11020),
        "first setpoint at {first_sp:?}"
    );
    assert!(
        f.mode_commands_after(Duration::ZERO)
            .iter()
            .all(|c| c.0 >= first_sp + Duration::from_millis(900)),
        "{:?}",
        f.mode_commands_after(Duration::ZERO)
    );
    let entry = f
        .mode_commands_after(Duration::ZERO)
        .into_iter()
        .find(|c| c.2 == MavResult::MAV_RESULT_ACCEPTED)
        .unwrap();
    assert_eq!(entry.1, px4::MAIN_OFFBOARD as f32);
    // Refused until 0.9 s of stream, retried every 0.3 s; asked at 1.0 s.
    let after = entry.0 - first_sp;
    assert!(
        after >= Duration::from_millis(990) && after <= Duration::from_millis(1030),
        "{after:?}"
    );
    assert!(
        log.texts
            .iter()
            .any(|t| t == "IRL: airborne and steady, taking over"),
        "{:?}",
        log.texts
    );
    let (report, _) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
}

/// A shutdown during the pilot's climb is no hand-back: the take-off is
/// PX4's, the daemon sent nothing and commands nothing.
#[test]
fn a_shutdown_during_the_pilots_climb_commands_nothing() {
    let mut f = takeoff_flight(30.0);
    while f.now() < Duration::from_secs(2) {
        f.step();
        px4_takeoff_script(&mut f);
    }
    let (report, f) = f.stop();
    assert_eq!(report.outcome, Outcome::Shutdown);
    assert!(f.vehicle.log.setpoints.is_empty());
    assert!(f.mode_commands_after(Duration::ZERO).is_empty());
    assert_eq!(px4::sub_mode(f.vehicle.ctl.custom_mode), px4::SUB_TAKEOFF);
}

/// A take-off that is not over within `takeoff_timeout_s` (wall) aborts
/// and says why; nothing was sent.
#[test]
fn a_takeoff_that_does_not_end_aborts_naming_why() {
    let mut f = takeoff_flight(4.0);
    while !f.done() {
        assert!(f.now() < Duration::from_secs(6), "no abort");
        f.step();
        px4_takeoff_script(&mut f);
    }
    let (report, f) = f.finish();
    assert_eq!(
        report.outcome,
        Outcome::Aborted {
            reason: "vehicle airborne but not steady: still in its take-off mode".into()
        }
    );
    assert!(f.vehicle.log.setpoints.is_empty());
    assert!(f.mode_commands_after(Duration::ZERO).is_empty());
}
