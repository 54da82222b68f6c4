//! The user's setpoints (`controller.reference.kind: external`) flown by
//! the learned policy against the bundled SITL, on the simulation's clock
//! (`compare::PilotFlight`: the daemon's pilot, messages as values): learn
//! on the figure-8, then a square streamed as a ground station streams it,
//! the stream stopped, a target far outside the geofence, a stranger's
//! setpoint. Every number is the plant's truth against the user's path.

use irl_pilot::compare::PilotFlight;
use irl_pilot::config::{Config, ReferenceConfig, RelearnOn, ShaperLimitsConfig};
use irl_pilot::record::{EventKind, FlightRecord};
use irl_sitl::Scenario;
use mavlink::dialects::common::{
    MavFrame, MavMessage, PositionTargetTypemask, SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// The ground station streams at 20 Hz.
const SETPOINT_PERIOD_US: u64 = 50_000;

fn flight(scenario: &str) -> PilotFlight {
    flight_in(Scenario::from_file(format!("{ROOT}/sitl/scenarios/{scenario}.yaml")).unwrap())
}

fn flight_in(sc: Scenario) -> PilotFlight {
    flight_with(
        &sc,
        ReferenceConfig::External {
            timeout_s: 1.0,
            limits: ShaperLimitsConfig::default(),
            learning: None,
            relearn_on: RelearnOn::UserReference,
        },
    )
}

/// `config/paper.yaml` with `reference` and a 600 s mission, against `sc`.
fn flight_with(sc: &Scenario, reference: ReferenceConfig) -> PilotFlight {
    let mut cfg = Config::from_file(format!("{ROOT}/config/paper.yaml")).unwrap();
    cfg.controller.reference = reference;
    cfg.mission.duration_s = 600.0;
    cfg.validate().unwrap();
    PilotFlight::new(cfg, sc, 1).unwrap()
}

fn setpoint(pos_ned: Vector3<f64>, vel_ned: Option<Vector3<f64>>) -> MavMessage {
    use PositionTargetTypemask as M;
    let mut mask = M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
    if vel_ned.is_none() {
        mask |= M::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    }
    let v = vel_ned.unwrap_or_default();
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        target_system: 1,
        target_component: 191,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: mask,
        x: pos_ned.x as f32,
        y: pos_ned.y as f32,
        z: pos_ned.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
        ..Default::default()
    })
}

/// The square of the issue: 2 m sides at 1 m/s, 1 s at each corner, from
/// `start` (NED) north, east, south, west. Position and velocity at `t_s`
/// since it began; `None` once done.
fn square(start: Vector3<f64>, t_s: f64) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let legs = [
        Vector3::new(2.0, 0.0, 0.0),
        Vector3::new(0.0, 2.0, 0.0),
        Vector3::new(-2.0, 0.0, 0.0),
        Vector3::new(0.0, -2.0, 0.0),
    ];
    let mut p = start;
    let mut t = t_s;
    for leg in legs {
        // 2 s along the side, then 1 s at the corner.
        if t < 2.0 {
            return Some((p + leg * (t / 2.0), leg / 2.0));
        }
        p += leg;
        if t < 3.0 {
            return Some((p, Vector3::zeros()));
        }
        t -= 3.0;
    }
    None
}

fn pos_ned(f: &PilotFlight) -> (u64, Vector3<f64>) {
    let s = f.status().last_state.expect("a state");
    (s.time_us, s.pos_ned_m)
}

fn ref_ned(f: &PilotFlight, time_us: u64) -> Vector3<f64> {
    irl_pilot::frames::ned_from_enu(&f.learner().reference_at(time_us).pos_enu_m)
}

fn run_until_user_reference(f: &mut PilotFlight) {
    for _ in 0..120_000_000 / 1000 {
        f.step();
        if f.learner().reference().is_user() {
            return;
        }
    }
    panic!("never learned and handed over in 120 s");
}

fn texts(f: &PilotFlight) -> Vec<String> {
    f.records()
        .iter()
        .filter_map(|r| match r {
            FlightRecord::Event { text, .. } => Some(text.clone()),
            _ => None,
        })
        .collect()
}

/// What a flown square measured.
struct SquareFlown {
    /// RMS distance to the shaped reference, m.
    rms_shaped: f64,
    /// RMS distance to the user's path, m.
    rms_user: f64,
    /// Closest approach to each corner, m.
    corner_best: [f64; 4],
    /// The last position sent, NED.
    last_sent: Vector3<f64>,
}

/// After the hand-over brake has settled, the square from where the
/// reference is, each setpoint made by `msg(position, velocity)` (NED) and
/// sent at 20 Hz on the ground-station link.
fn fly_square(
    f: &mut PilotFlight,
    msg: impl Fn(Vector3<f64>, Vector3<f64>) -> MavMessage,
) -> SquareFlown {
    for _ in 0..3000 {
        f.step();
    }
    let (t1, _) = pos_ned(f);
    let start = ref_ned(f, t1);
    let mut next_sp = t1;
    let (mut se_shaped, mut se_user, mut n) = (0.0, 0.0, 0u32);
    let mut corner_best = [f64::INFINITY; 4];
    let corners = [
        start + Vector3::new(2.0, 0.0, 0.0),
        start + Vector3::new(2.0, 2.0, 0.0),
        start + Vector3::new(0.0, 2.0, 0.0),
        start,
    ];
    let mut last_sent = start;
    let mut last_t = 0;
    loop {
        f.step();
        let (t, p) = pos_ned(f);
        let ts = (t - t1) as f64 * 1e-6;
        let Some((user_p, user_v)) = square(start, ts) else {
            break;
        };
        if t >= next_sp {
            next_sp += SETPOINT_PERIOD_US;
            f.gcs(255, 190, &msg(user_p, user_v));
            last_sent = user_p;
        }
        if t != last_t {
            last_t = t;
            se_shaped += (p - ref_ned(f, t)).norm_squared();
            se_user += (p - user_p).norm_squared();
            n += 1;
        }
        for (k, c) in corners.iter().enumerate() {
            corner_best[k] = corner_best[k].min((p - c).norm());
        }
    }
    SquareFlown {
        rms_shaped: (se_shaped / n as f64).sqrt(),
        rms_user: (se_user / n as f64).sqrt(),
        corner_best,
        last_sent,
    }
}

#[test]
fn a_streamed_square_is_flown_by_the_learned_policy_then_held_when_the_stream_stops() {
    let mut f = flight("paper");
    run_until_user_reference(&mut f);
    assert!(
        texts(&f)
            .iter()
            .any(|t| t.contains("learned, holding for setpoints")),
        "{:?}",
        texts(&f)
    );
    let sq = fly_square(&mut f, |p, v| setpoint(p, Some(v)));
    let (rms_shaped, rms_user, corner_best, last_sent) =
        (sq.rms_shaped, sq.rms_user, sq.corner_best, sq.last_sent);
    assert!(rms_shaped < 0.05, "{rms_shaped}");
    // The square's corners stop and start at once; the shaped reference
    // takes them within the acceleration and jerk limits.
    assert!(rms_user < 0.35, "{rms_user}");
    for (k, d) in corner_best.iter().enumerate() {
        assert!(*d < 0.3, "corner {k}: {d} m");
    }
    assert!(
        f.setpoint_counts().accepted > 200,
        "{:?}",
        f.setpoint_counts()
    );

    // The stream stops: after the timeout the reference brakes and holds;
    // the vehicle stays within 0.3 m of the held point for 10 s.
    for _ in 0..1500 {
        f.step();
    }
    assert!(
        texts(&f)
            .iter()
            .any(|t| t.contains("no setpoint for 1.0 s, holding")),
        "{:?}",
        texts(&f)
    );
    // The point held: where the reference can stop from where it was.
    let held =
        irl_pilot::frames::ned_from_enu(&f.learner().reference().target().unwrap().pos_enu_m);
    assert!(
        (held - last_sent).norm() < 0.3,
        "held {held:?} vs last {last_sent:?}"
    );
    let mut worst: f64 = 0.0;
    let mut ref_moved: f64 = 0.0;
    for _ in 0..10_000 {
        f.step();
        let (t, p) = pos_ned(&f);
        worst = worst.max((p - held).norm());
        ref_moved = ref_moved.max((ref_ned(&f, t) - held).norm());
    }
    assert!(
        ref_moved < 0.05,
        "the reference holds still: {ref_moved} m off the point"
    );
    println!("hold: within {worst:.4} m of the held point for 10 s");
    assert!(worst < 0.3, "{worst}");
}

/// The same square streamed in latitude and longitude
/// (SET_POSITION_TARGET_GLOBAL_INT, altitude above home), as a planner
/// working on a map sends it. The pilot asked the SITL for its
/// GPS_GLOBAL_ORIGIN; the test places the square with the SITL's own
/// flat-earth offsets from its home, not the daemon's projection. The
/// vehicle flies it where it flies the local square, and publishes the
/// reference in latitude and longitude too (POSITION_TARGET_GLOBAL_INT).
#[test]
fn a_square_streamed_in_latitude_and_longitude_is_flown_where_the_local_one_is() {
    let sc = Scenario::from_file(format!("{ROOT}/sitl/scenarios/paper.yaml")).unwrap();
    let home = sc.home.clone();
    let mut f = flight_in(sc);
    run_until_user_reference(&mut f);
    let geo = f.status().geo;
    let origin = geo.origin.expect("the vehicle's origin, asked for");
    assert!(geo.origin_reported, "from GPS_GLOBAL_ORIGIN: {geo:?}");
    assert!((origin.lat_deg - home.lat_deg).abs() < 1e-7, "{origin:?}");
    assert!((origin.lon_deg - home.lon_deg).abs() < 1e-7, "{origin:?}");
    assert!((origin.alt_amsl_m - home.alt_m).abs() < 1e-3, "{origin:?}");
    assert_eq!(geo.home_amsl_m, Some(home.alt_m));

    const R: f64 = 6_371_000.0;
    let lat0 = home.lat_deg.to_radians();
    let global = |p: Vector3<f64>, v: Vector3<f64>| {
        use mavlink::dialects::common::SET_POSITION_TARGET_GLOBAL_INT_DATA as D;
        use PositionTargetTypemask as M;
        let lat = home.lat_deg + (p.x / R).to_degrees();
        let lon = home.lon_deg + (p.y / (R * lat0.cos())).to_degrees();
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(D {
            target_system: 1,
            target_component: 191,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            type_mask: M::POSITION_TARGET_TYPEMASK_AX_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
                | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
                | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
            lat_int: (lat * 1e7).round() as i32,
            lon_int: (lon * 1e7).round() as i32,
            alt: -p.z as f32,
            vx: v.x as f32,
            vy: v.y as f32,
            vz: v.z as f32,
            ..Default::default()
        })
    };
    let sq = fly_square(&mut f, global);
    println!(
        "global square: RMS {:.4} m to the shaped reference, {:.4} m to the user's path; corners {:?} m",
        sq.rms_shaped, sq.rms_user, sq.corner_best
    );
    assert!(sq.rms_shaped < 0.05, "{}", sq.rms_shaped);
    assert!(sq.rms_user < 0.35, "{}", sq.rms_user);
    for (k, d) in sq.corner_best.iter().enumerate() {
        assert!(*d < 0.3, "corner {k}: {d} m");
    }
    let counts = f.setpoint_counts();
    assert!(counts.accepted > 200 && counts.refused == 0, "{counts:?}");

    // The published reference in latitude and longitude is the local one.
    let (mut pairs, mut worst) = (0, 0.0f64);
    let mut local = std::collections::HashMap::new();
    for m in f.gcs_sent() {
        match m {
            MavMessage::POSITION_TARGET_LOCAL_NED(l) => {
                local.insert(l.time_boot_ms, Vector3::new(l.x, l.y, l.z).cast::<f64>());
            }
            MavMessage::POSITION_TARGET_GLOBAL_INT(g) => {
                let Some(l) = local.get(&g.time_boot_ms) else {
                    continue;
                };
                let n = (f64::from(g.lat_int) * 1e-7 - home.lat_deg).to_radians() * R;
                let e = (f64::from(g.lon_int) * 1e-7 - home.lon_deg).to_radians() * R * lat0.cos();
                let d = home.alt_m - f64::from(g.alt);
                worst = worst.max((Vector3::new(n, e, d) - l).norm());
                pairs += 1;
            }
            _ => {}
        }
    }
    println!(
        "POSITION_TARGET_GLOBAL_INT: {pairs} beside the local target, worst {worst:.4} m apart"
    );
    assert!(pairs > 50, "{pairs}");
    // degE7 is 1.1 cm of latitude.
    assert!(worst < 0.02, "{worst}");
}

#[test]
fn a_target_far_outside_the_geofence_is_clamped_and_a_strangers_setpoint_dropped() {
    let mut f = flight("paper");
    run_until_user_reference(&mut f);
    let centre = {
        // The fence is centred on the take-over point: the first state the
        // learning controller flew.
        f.records()
            .iter()
            .find_map(|r| match r {
                FlightRecord::State { pos_ned_m, .. } => Some(Vector3::from(*pos_ned_m)),
                _ => None,
            })
            .unwrap()
    };
    // A stranger on the vehicle link: dropped, counted.
    f.inject(42, 1, &setpoint(centre + Vector3::new(5.0, 0.0, 0.0), None));
    assert_eq!(f.setpoint_counts().foreign, 1);
    // 100 m north of the fence's edge, streamed.
    let far = centre + Vector3::new(150.0, 0.0, 0.0);
    let mut max_r: f64 = 0.0;
    for k in 0..60_000u64 {
        if k % 50 == 0 {
            f.gcs(255, 190, &setpoint(far, None));
        }
        f.step();
        let (_, p) = pos_ned(&f);
        max_r = max_r.max(((p.x - centre.x).powi(2) + (p.y - centre.y).powi(2)).sqrt());
    }
    let c = f.setpoint_counts();
    println!("fence: farthest {max_r:.3} m from the take-over point; {c:?}");
    assert!(c.clamped > 100 && c.accepted == c.clamped, "{c:?}");
    assert!(max_r <= 50.3, "flew past the fence: {max_r} m");
    assert!(max_r > 45.0, "went toward it: {max_r} m");
    assert!(
        texts(&f)
            .iter()
            .any(|t| t.contains("outside the geofence (cylinder 50 m")),
        "{:?}",
        texts(&f)
    );
    let evs: Vec<_> = f
        .records()
        .iter()
        .filter(|r| matches!(r, FlightRecord::Event { kind: EventKind::Statustext, text, .. } if text.contains("geofence")))
        .collect();
    assert!(evs.len() < 20, "announced, not flooded: {}", evs.len());
}

/// Remark 4 during the user's flight: the payload grows by 30 % in the
/// middle of a square; the mass change is detected, the policy re-learned
/// on the user's reference (probing on), and the square finished: its
/// second lap's corners within 0.3 m.
#[test]
fn a_payload_step_during_the_square_is_relearned_and_the_square_finished() {
    let text = std::fs::read_to_string(format!("{ROOT}/sitl/scenarios/paper.yaml")).unwrap();
    let sc = Scenario::from_yaml_str(&format!(
        "{text}\nevents:\n  - at_s: 15\n    mass_scale: 1.3\n"
    ))
    .unwrap();
    let mut f = flight_in(sc);
    run_until_user_reference(&mut f);
    for _ in 0..3000 {
        f.step();
    }
    let (t1, _) = pos_ned(&f);
    let start = ref_ned(&f, t1);
    let laps = 3;
    let mut next_sp = t1;
    let mut second_lap_best = [f64::INFINITY; 4];
    let corners = [
        start + Vector3::new(2.0, 0.0, 0.0),
        start + Vector3::new(2.0, 2.0, 0.0),
        start + Vector3::new(0.0, 2.0, 0.0),
        start,
    ];
    loop {
        f.step();
        let (t, p) = pos_ned(&f);
        let ts = (t - t1) as f64 * 1e-6;
        let lap = (ts / 12.0) as usize;
        if lap >= laps {
            break;
        }
        let (user_p, user_v) = square(start, ts - 12.0 * lap as f64).unwrap();
        if t >= next_sp {
            next_sp += SETPOINT_PERIOD_US;
            f.gcs(255, 190, &setpoint(user_p, Some(user_v)));
        }
        if lap == laps - 1 {
            for (k, c) in corners.iter().enumerate() {
                second_lap_best[k] = second_lap_best[k].min((p - c).norm());
            }
        }
    }
    let kinds: Vec<EventKind> = f
        .records()
        .iter()
        .filter_map(|r| match r {
            FlightRecord::Event { kind, .. } => Some(*kind),
            _ => None,
        })
        .collect();
    println!("payload: last lap's corners within {second_lap_best:?} m");
    let change = kinds.iter().position(|k| *k == EventKind::MassChange);
    let relearned = kinds.iter().rposition(|k| *k == EventKind::Relearned);
    assert!(
        matches!((change, relearned), (Some(c), Some(r)) if r > c),
        "{kinds:?}"
    );
    assert!(
        f.status().failsafes.is_empty(),
        "{:?}",
        f.status().failsafes
    );
    assert!(
        f.learner().reference().is_user(),
        "still the user's reference"
    );
    for (k, d) in second_lap_best.iter().enumerate() {
        assert!(*d < 0.3, "corner {k}: {d} m");
    }
}

/// A setpoint's yaw (NED: 0 north, clockwise) is flown: the vehicle turns
/// to face east; a sign flip in the NED/ENU conversion would face west, and
/// a step in psi_d (not turned at USER_YAW_RATE_RADPS) leaves it 27 degrees
/// short, held there by the observer's body-rate feed-forward.
#[test]
fn the_setpoints_yaw_is_flown() {
    let mut f = flight("paper");
    run_until_user_reference(&mut f);
    let (t, _) = pos_ned(&f);
    let here = ref_ned(&f, t);
    let mut m = setpoint(here, None);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &mut m {
        d.type_mask
            .remove(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE);
        d.yaw = std::f32::consts::FRAC_PI_2;
    }
    // psi_d turns at 0.5 rad/s: 90 degrees in 3.1 s.
    for k in 0..8000u64 {
        if k % 50 == 0 {
            f.gcs(255, 190, &m);
        }
        f.step();
    }
    let q = f.status().last_state.unwrap().q_ned_frd;
    let yaw = q.euler_angles().2;
    println!("yaw after 8 s: {:.3} rad", yaw);
    assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 0.05, "{yaw}");
    let (_, p) = pos_ned(&f);
    assert!((p - here).norm() < 0.1, "turned in place: {:?}", p - here);
}

/// A QGroundControl `.plan` (tests/plans/five_waypoints.plan: take-off,
/// five waypoints with hold times, land) flown end to end after learning:
/// each waypoint reached within 0.3 m in order, then the hand-back to LAND.
#[test]
fn a_qgroundcontrol_plan_is_flown_end_to_end() {
    let sc = Scenario::from_file(format!("{ROOT}/sitl/scenarios/paper.yaml")).unwrap();
    let plan = irl_pilot::config::plan::load(std::path::Path::new(&format!(
        "{ROOT}/tests/plans/five_waypoints.plan"
    )))
    .unwrap();
    // Where each waypoint is in the SITL's frame, by the SITL's own
    // flat-earth offsets from its home (the origin it reports).
    let home = sc.home.clone();
    let lat0 = home.lat_deg.to_radians();
    let wps: Vec<Vector3<f64>> = plan
        .waypoints
        .iter()
        .map(|w| {
            let r = 6_371_000.0;
            let up = if w.at.above_home {
                w.at.alt_m
            } else {
                w.at.alt_m - home.alt_m
            };
            Vector3::new(
                (w.at.lat_deg - home.lat_deg).to_radians() * r,
                (w.at.lon_deg - home.lon_deg).to_radians() * r * lat0.cos(),
                -up,
            )
        })
        .collect();
    let mut f = flight_with(
        &sc,
        ReferenceConfig::Plan {
            file: format!("{ROOT}/tests/plans/five_waypoints.plan").into(),
            limits: ShaperLimitsConfig::default(),
            learning: None,
            relearn_on: RelearnOn::UserReference,
        },
    );
    let mut best = vec![f64::INFINITY; plan.waypoints.len()];
    for _ in 0..200_000 {
        f.step();
        if f.outcome().is_some() {
            break;
        }
        if f.learner().reference().is_user() {
            let (_, p) = pos_ned(&f);
            for (k, w) in wps.iter().enumerate() {
                best[k] = best[k].min((p - w).norm());
            }
        }
    }
    let t = texts(&f);
    println!(
        "plan: closest to each waypoint {best:?} m; {:?}",
        f.outcome()
    );
    assert!(
        t.iter()
            .any(|x| x.contains("plan placed by the vehicle's origin")),
        "{t:?}"
    );
    for k in 1..=5 {
        assert!(
            t.iter()
                .any(|x| x.contains(&format!("plan waypoint {k} reached"))),
            "waypoint {k}: {t:?}"
        );
    }
    for (k, d) in best.iter().enumerate() {
        assert!(*d < 0.3, "waypoint {}: {d} m", k + 1);
    }
    assert!(
        t.iter().any(|x| x.contains("plan complete, landing"))
            && t.iter()
                .any(|x| x.contains("hand back to Land (plan complete)")),
        "{t:?}"
    );
    assert!(f.outcome().is_some(), "the run ended with the hand-back");
}

/// `relearn_on: manoeuvre`: a re-learning (here asked for by the ground
/// station) flies the learning manoeuvre again where the reference is, says
/// so, and the user's target is taken again after the re-learned switch.
#[test]
fn relearning_on_the_manoeuvre_comes_back_to_the_users_target() {
    let sc = Scenario::from_file(format!("{ROOT}/sitl/scenarios/paper.yaml")).unwrap();
    let mut f = flight_with(
        &sc,
        ReferenceConfig::External {
            timeout_s: 60.0,
            limits: ShaperLimitsConfig::default(),
            learning: None,
            relearn_on: RelearnOn::Manoeuvre,
        },
    );
    run_until_user_reference(&mut f);
    let (t, _) = pos_ned(&f);
    let goal = ref_ned(&f, t) + Vector3::new(1.0, 0.5, 0.0);
    f.gcs(255, 190, &setpoint(goal, None));
    for _ in 0..8000 {
        f.step();
    }
    let relearn = MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 191,
        command: mavlink::dialects::common::MavCmd::MAV_CMD_USER_1,
        ..Default::default()
    });
    f.gcs(255, 190, &relearn);
    assert!(!f.learner().reference().is_user(), "the manoeuvre flies");
    // The events are told after the next state.
    for _ in 0..100 {
        f.step();
    }
    assert!(
        texts(&f)
            .iter()
            .any(|t| t == "re-learning on the learning manoeuvre"),
        "{:?}",
        texts(&f)
    );
    run_until_user_reference(&mut f);
    for _ in 0..8000 {
        f.step();
    }
    let (_, p) = pos_ned(&f);
    println!(
        "after the re-learned switch: {:.3} m from the user's target",
        (p - goal).norm()
    );
    assert!((p - goal).norm() < 0.1, "{:?}", p - goal);
}

/// A yaw rate without a yaw turns the vehicle at that rate (NED:
/// clockwise positive) while the setpoints stream.
#[test]
fn the_setpoints_yaw_rate_is_flown() {
    let mut f = flight("paper");
    run_until_user_reference(&mut f);
    let (t, _) = pos_ned(&f);
    let here = ref_ned(&f, t);
    let yaw0 = f.status().last_state.unwrap().q_ned_frd.euler_angles().2;
    let mut m = setpoint(here, None);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) = &mut m {
        d.type_mask
            .remove(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE);
        d.yaw_rate = 0.3;
    }
    for k in 0..5000u64 {
        if k % 50 == 0 {
            f.gcs(255, 190, &m);
        }
        f.step();
    }
    let yaw = f.status().last_state.unwrap().q_ned_frd.euler_angles().2;
    println!("yaw rate 0.3 rad/s for 5 s: turned {:.3} rad", yaw - yaw0);
    assert!(((yaw - yaw0) - 1.5).abs() < 0.2, "{}", yaw - yaw0);
}

/// The stream stops while the target moves at 0.9 m/s: the target is
/// carried on for at most 0.25 s, the reference brakes and holds, and the
/// vehicle stays within 0.3 m of the held point for 10 s; the held point is
/// within the braking distance of the last setpoint.
#[test]
fn a_stream_that_stops_mid_path_at_speed_holds_near_the_last_setpoint() {
    let mut f = flight("paper");
    run_until_user_reference(&mut f);
    for _ in 0..3000 {
        f.step();
    }
    let (t1, _) = pos_ned(&f);
    let start = ref_ned(&f, t1);
    let v = Vector3::new(0.9, 0.0, 0.0);
    let mut next_sp = t1;
    let mut last = start;
    loop {
        f.step();
        let (t, _) = pos_ned(&f);
        let ts = (t - t1) as f64 * 1e-6;
        if ts > 4.0 {
            break;
        }
        if t >= next_sp {
            next_sp += SETPOINT_PERIOD_US;
            last = start + v * ts;
            f.gcs(255, 190, &setpoint(last, Some(v)));
        }
    }
    for _ in 0..3000 {
        f.step();
    }
    let held =
        irl_pilot::frames::ned_from_enu(&f.learner().reference().target().unwrap().pos_enu_m);
    let mut worst: f64 = 0.0;
    for _ in 0..10_000 {
        f.step();
        let (_, p) = pos_ned(&f);
        worst = worst.max((p - held).norm());
    }
    let ahead = (held - last).norm();
    println!("stopped at 0.9 m/s: held point {ahead:.3} m past the last setpoint; within {worst:.3} m of it for 10 s");
    assert!(worst < 0.3, "{worst}");
    assert!(ahead < 0.8, "{ahead}");
}
