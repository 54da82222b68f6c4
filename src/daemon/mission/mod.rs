//! The mission task: the flight sequence, driven by the vehicle events the
//! control task forwards. This file: its state, event waits, commands with ACK retry.

use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavMessage, MavResult, MavSeverity, COMMAND_ACK_DATA, HEARTBEAT_DATA,
};
use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::link::profile::Autopilot;
use crate::link::telemetry;
use crate::link::Link;

use crate::daemon::messages::{ControlCmd, ControlStatus, VehicleEvent};
use crate::daemon::options::Outcome;

mod hand_back;
mod params;
mod sequence;
mod takeoff;

/// True when a COMMAND_ACK answers our `cmd`: same command, and addressed to
/// us (we send as the vehicle's system id, component 191). Behind a router
/// the vehicle also acks the GCS's commands; 0 = an autopilot that does not
/// fill the MAVLink 2 extension fields.
fn ack_answers(
    a: &COMMAND_ACK_DATA,
    cmd: &mavlink::dialects::common::COMMAND_LONG_DATA,
    our_sysid: u8,
) -> bool {
    a.command == cmd.command
        && (a.target_system == 0 || a.target_system == our_sysid)
        && (a.target_component == 0 || a.target_component == telemetry::COMPANION_COMPONENT_ID)
}

pub(super) struct Mission {
    pub(super) cfg: Arc<Config>,
    pub(super) link: Link,
    pub(super) cmds: mpsc::UnboundedSender<ControlCmd>,
    pub(super) events: mpsc::UnboundedReceiver<VehicleEvent>,
    pub(super) status: watch::Receiver<ControlStatus>,
    pub(super) texts: mpsc::UnboundedSender<(MavSeverity, String)>,
    pub(super) shutdown: watch::Receiver<bool>,
    pub(super) last_hb: Option<(Instant, HEARTBEAT_DATA)>,
    pub(super) resumed: bool,
}

impl Mission {
    fn say(&self, sev: MavSeverity, text: impl Into<String>) {
        let text = text.into();
        tracing::info!(%text, "mission");
        let _ = self.texts.send((sev, text));
    }

    fn vehicle(&self) -> (u8, u8, Autopilot) {
        self.status.borrow().vehicle.expect("vehicle known")
    }

    /// Waits for the next vehicle event, a shutdown, or the timeout.
    async fn next_event(&mut self, timeout: Duration) -> Result<Option<VehicleEvent>, Outcome> {
        let shut = self.shutdown.clone();
        if *shut.borrow() {
            return Err(Outcome::Shutdown);
        }
        let mut shut = shut;
        tokio::select! {
            e = self.events.recv() => match e {
                Some(VehicleEvent::Heartbeat(hb)) => {
                    self.last_hb = Some((Instant::now(), hb.clone()));
                    Ok(Some(VehicleEvent::Heartbeat(hb)))
                }
                // Only a trigger that ends control ends the mission; a
                // fallback (tracking error, learner divergence) keeps flying
                // the behaviour policy.
                Some(VehicleEvent::Failsafe(t)) if t.ends_control(&self.cfg.failsafe) => {
                    Err(Outcome::Failsafe { trigger: t.name().into() })
                }
                Some(VehicleEvent::Failsafe(t)) => {
                    tracing::warn!(trigger = t.name(), "failsafe: flying on with the behaviour policy");
                    Ok(Some(VehicleEvent::Failsafe(t)))
                }
                Some(VehicleEvent::LinkClosed(r)) => Err(Outcome::Aborted { reason: r }),
                Some(e) => Ok(Some(e)),
                None => Err(Outcome::Aborted { reason: "control task ended".into() }),
            },
            _ = shut.changed() => Err(Outcome::Shutdown),
            _ = tokio::time::sleep(timeout) => Ok(None),
        }
    }

    /// Sends a command and waits for its ACK, retrying; returns the result.
    async fn command(
        &mut self,
        cmd: mavlink::dialects::common::COMMAND_LONG_DATA,
        attempts: u32,
    ) -> Result<Option<MavResult>, Outcome> {
        let (vs, _, _) = self.vehicle();
        for _ in 0..attempts {
            self.link
                .send(vs, &MavMessage::COMMAND_LONG(cmd.clone()))
                .await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Ack(a)) = self.next_event(left).await? {
                    if ack_answers(&a, &cmd, vs) && a.result != MavResult::MAV_RESULT_IN_PROGRESS {
                        return Ok(Some(a.result));
                    }
                }
            }
        }
        Ok(None)
    }

    /// Waits until `pred` holds on the control status, checking every 20 ms.
    async fn wait_status(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&ControlStatus, Option<&HEARTBEAT_DATA>) -> bool,
    ) -> Result<bool, Outcome> {
        let deadline = Instant::now() + timeout;
        loop {
            {
                let st = self.status.borrow();
                if pred(&st, self.last_hb.as_ref().map(|h| &h.1)) {
                    return Ok(true);
                }
            }
            let Some(left) = deadline.checked_duration_since(Instant::now()) else {
                return Ok(false);
            };
            self.next_event(left.min(Duration::from_millis(20))).await?;
        }
    }

    pub(super) async fn run(&mut self) -> Outcome {
        match self.fly().await {
            Ok(o) | Err(o) => o,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::ack_answers;
    use crate::link::profile;
    use mavlink::dialects::common::{MavResult, COMMAND_ACK_DATA};

    /// Review finding 11: an ACK of the same command meant for a GCS (or
    /// another companion) behind a router is not ours.
    #[test]
    fn acks_for_other_components_are_not_ours() {
        let cmd = profile::Autopilot::Px4.set_mode_command((1, 1), 0);
        let ack = |sys: u8, comp: u8| COMMAND_ACK_DATA {
            command: cmd.command,
            result: MavResult::MAV_RESULT_ACCEPTED,
            target_system: sys,
            target_component: comp,
            ..Default::default()
        };
        assert!(ack_answers(&ack(1, 191), &cmd, 1));
        assert!(ack_answers(&ack(0, 0), &cmd, 1), "no extension fields");
        assert!(!ack_answers(&ack(255, 190), &cmd, 1), "the GCS's ack");
        assert!(!ack_answers(&ack(1, 197), &cmd, 1), "another companion's");
        assert!(!ack_answers(&ack(2, 191), &cmd, 1));
        let other = COMMAND_ACK_DATA {
            command: mavlink::dialects::common::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            ..ack(1, 191)
        };
        assert!(!ack_answers(&other, &cmd, 1));
    }
}
