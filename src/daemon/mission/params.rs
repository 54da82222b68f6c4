//! Reading and setting vehicle parameters.

use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavMessage, PARAM_REQUEST_READ_DATA};

use crate::link::profile;
use crate::link::telemetry::char_array_str;

use crate::daemon::messages::VehicleEvent;
use crate::daemon::options::Outcome;

use super::Mission;

impl Mission {
    pub(super) async fn read_param(&mut self, name: &str) -> Result<Option<f32>, Outcome> {
        let (vs, vc, _) = self.vehicle();
        let mut id = [0u8; 16];
        id[..name.len()].copy_from_slice(name.as_bytes());
        let req = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: vs,
            target_component: vc,
            param_id: id.into(),
        });
        for _ in 0..3 {
            self.link.send(vs, &req).await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Param(p)) = self.next_event(left).await? {
                    if char_array_str(&p.param_id[..]) == name {
                        return Ok(Some(p.param_value));
                    }
                }
            }
        }
        Ok(None)
    }

    /// Sets a REAL32 parameter; true once the vehicle echoes the new value.
    pub(super) async fn set_param(&mut self, name: &str, value: f32) -> Result<bool, Outcome> {
        let (vs, vc, _) = self.vehicle();
        let msg = MavMessage::PARAM_SET(profile::param_set_real32((vs, vc), name, value));
        for _ in 0..3 {
            self.link.send(vs, &msg).await;
            let deadline = Instant::now() + Duration::from_millis(500);
            while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                if let Some(VehicleEvent::Param(p)) = self.next_event(left).await? {
                    if char_array_str(&p.param_id[..]) == name {
                        return Ok((p.param_value - value).abs() <= 1e-3 * value.abs().max(1.0));
                    }
                }
            }
        }
        Ok(false)
    }
}
