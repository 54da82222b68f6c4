//! [`FakePx4`] on a UDP socket (127.0.0.1, port 0) and tokio's clock (the
//! wall clock, or simulated time under a paused test runtime). It
//! uses the `mavlink` crate's sans-IO codec on a plain socket, not the
//! daemon's link code.

use crate::pilot::drive::Vehicle as _;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion};
use tokio::net::UdpSocket;
use tokio::sync::watch;

use super::fake_px4::{FakeControl, FakeLog, FakePx4};

struct Shared {
    px4: FakePx4,
    peer: Option<SocketAddr>,
}

/// A running fake vehicle.
pub struct FakeVehicle {
    sock: Arc<UdpSocket>,
    shared: Arc<Mutex<Shared>>,
    start: Instant,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    /// Bumped on every datagram received: what a waiting test wakes on.
    received: watch::Receiver<u64>,
    /// Its address (give the daemon `udpout:<addr>`).
    pub addr: SocketAddr,
}

fn encode(h: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(300);
    let _ = mavlink::write_v2_msg(&mut buf, h, msg);
    buf
}

impl FakeVehicle {
    /// Starts on 127.0.0.1:0, publishing ODOMETRY at `rate_hz` (wall clock)
    /// once the daemon has spoken, hovering at 1.5 m, PX4 in POSCTL, armed.
    pub async fn start(rate_hz: f64) -> std::io::Result<Self> {
        let sock = Arc::new(UdpSocket::bind("127.0.0.1:0").await?);
        let addr = sock.local_addr()?;
        let shared = Arc::new(Mutex::new(Shared {
            px4: FakePx4::new(rate_hz),
            peer: None,
        }));
        let start = Instant::now();
        let (bump, received) = watch::channel(0u64);
        let rx = tokio::spawn(Self::rx_loop(sock.clone(), shared.clone(), start, bump));
        let tx = tokio::spawn(Self::tx_loop(sock.clone(), shared.clone(), start, rate_hz));
        Ok(Self {
            sock,
            shared,
            start,
            tasks: vec![rx, tx],
            received,
            addr,
        })
    }

    /// The daemon URL for this vehicle.
    pub fn url(&self) -> String {
        format!("udpout:{}", self.addr)
    }

    /// Sends to a companion listening on `addr` (its `udpin` link) from
    /// now on, without waiting for it to speak first.
    pub fn connect(&self, addr: SocketAddr) {
        let mut s = self.shared.lock().unwrap();
        s.peer = Some(addr);
        s.px4.start_talking();
    }

    /// A copy of the log.
    pub fn log(&self) -> FakeLog {
        self.shared.lock().unwrap().px4.log.clone()
    }

    /// Changes the knobs.
    pub fn control(&self, f: impl FnOnce(&mut FakeControl)) {
        f(&mut self.shared.lock().unwrap().px4.ctl)
    }

    /// The knobs.
    pub fn state(&self) -> FakeControl {
        self.shared.lock().unwrap().px4.ctl.clone()
    }

    /// Waits (no sleeping: it wakes on each datagram from the daemon) until
    /// `f` holds on the stand-in, at most `limit`; false on the timeout.
    pub async fn wait_until(&self, limit: Duration, f: impl Fn(&FakePx4) -> bool) -> bool {
        let deadline = tokio::time::Instant::now() + limit;
        let mut rx = self.received.clone();
        loop {
            if f(&self.shared.lock().unwrap().px4) {
                return true;
            }
            match tokio::time::timeout_at(deadline, rx.changed()).await {
                Ok(Ok(())) => {}
                _ => return f(&self.shared.lock().unwrap().px4),
            }
        }
    }

    /// Datagrams received from the daemon so far (also while `link_cut`).
    pub fn datagrams_received(&self) -> u64 {
        *self.received.borrow()
    }

    /// Time since start (tokio's clock).
    pub fn elapsed(&self) -> Duration {
        self.start.elapsed()
    }

    /// Sends raw bytes to the daemon (malformed-frame tests).
    pub async fn send_raw(&self, bytes: &[u8]) {
        let peer = self.shared.lock().unwrap().peer;
        if let Some(p) = peer {
            let _ = self.sock.send_to(bytes, p).await;
        }
    }

    /// Sends a message as another system/component.
    pub async fn send_as(&self, sysid: u8, compid: u8, msg: &MavMessage) {
        let h = MavHeader {
            system_id: sysid as u32,
            component_id: compid,
            sequence: 0,
        };
        self.send_raw(&encode(h, msg)).await;
    }

    /// A hovering ODOMETRY at `time_us` (for injection tests).
    pub fn odometry(time_us: u64, pos: [f32; 3], vel: [f32; 3]) -> MavMessage {
        FakePx4::odometry(time_us, pos, vel)
    }

    /// Sends a TIMESYNC request as PX4 does.
    pub async fn send_timesync_request(&self) {
        self.send_as(1, 1, &FakePx4::timesync_request()).await;
    }

    async fn tx_loop(
        sock: Arc<UdpSocket>,
        shared: Arc<Mutex<Shared>>,
        start: Instant,
        rate_hz: f64,
    ) {
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        loop {
            tick.tick().await;
            let (peer, msgs) = {
                let mut s = shared.lock().unwrap();
                let msgs = s.px4.poll(start.elapsed());
                (s.peer, msgs)
            };
            let Some(peer) = peer else { continue };
            for (h, m) in msgs {
                let _ = sock.send_to(&encode(h, &m), peer).await;
            }
        }
    }

    async fn rx_loop(
        sock: Arc<UdpSocket>,
        shared: Arc<Mutex<Shared>>,
        start: Instant,
        bump: watch::Sender<u64>,
    ) {
        let mut buf = vec![0u8; 2048];
        loop {
            let Ok((n, from)) = sock.recv_from(&mut buf).await else {
                return;
            };
            let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
            let mut replies = Vec::new();
            while let Ok((h, msg)) = reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                let mut s = shared.lock().unwrap();
                s.peer = Some(from);
                let now = start.elapsed();
                replies.extend(s.px4.on_message(now, &h, &msg));
            }
            for (h, r) in replies {
                let _ = sock.send_to(&encode(h, &r), from).await;
            }
            bump.send_modify(|n| *n += 1);
        }
    }
}

impl Drop for FakeVehicle {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}
