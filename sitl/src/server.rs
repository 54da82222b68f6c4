//! The MAVLink server: UDP sockets per link, the clock (free-running at a
//! speed factor, or lockstep with the companion), fault injection, and the
//! [`ServerHandle`] through which an embedding program watches the vehicle.
//!
//! One task owns the vehicle ([`Endpoint`]) and the clock; one small task per
//! link receives datagrams, splits them into frames and forwards them.
//!
//! **Lockstep.** The state message is ODOMETRY. While a SET_ATTITUDE_TARGET
//! stream is active on a link, the vehicle publishes ODOMETRY stamped `t` and
//! does not advance past the next ODOMETRY time until a SET_ATTITUDE_TARGET
//! with `time_boot_ms >= t / 1000` arrives on that link (or the wall-clock
//! timeout passes). Everything that link sends is acted on at the next
//! ODOMETRY instant, so a setpoint takes effect exactly one state period
//! after the state it answers, independent of wall-clock jitter: same seed +
//! lockstep + a deterministic companion = the same flight, bit for bit (a
//! companion that also sends commands must send them *before* the answering
//! setpoint: what arrives after the answer acts one state period later). Two
//! timeouts in a row end lockstep until the next setpoint; meanwhile the
//! clock runs at `idle_speed`.

use crate::endpoint::{Endpoint, ProtoStats, COMPONENT_ID};
use crate::link::{self, Decoded, LinkMode, LinkUrl};
use crate::scenario::{LinkFaults, Scenario};
use crate::sim::Measurement;
use crate::vehicle::Mode;
use irl_range::Range;
use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::sync::oneshot;
use tokio::time::Instant;

/// How simulation time relates to wall-clock time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// Free-running at this multiple of real time (1.0 = real time).
    Speed(f64),
    /// Advance with the companion's answers (see the module doc).
    Lockstep { timeout: Duration },
}

/// Server configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerOptions {
    /// PX4-like URLs, `udpin:IP:PORT` (port 0 = pick one) or `udpout:IP:PORT`.
    pub links: Vec<String>,
    pub clock: ClockMode,
    /// Seed of the gusts, the sensor noise and the link faults.
    pub seed: u64,
    /// Speed while lockstep is not engaged (no setpoint stream yet).
    pub idle_speed: f64,
}

impl Default for ServerOptions {
    /// PX4 SITL's defaults: the companion at udpout 127.0.0.1:14540, a ground
    /// station at udpout 127.0.0.1:14550, real time.
    fn default() -> Self {
        ServerOptions {
            links: vec![
                "udpout:127.0.0.1:14540".into(),
                "udpout:127.0.0.1:14550".into(),
            ],
            clock: ClockMode::Speed(1.0),
            seed: 0,
            idle_speed: 1.0,
        }
    }
}

/// Why the server did not start.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Link(#[from] link::LinkError),
    #[error("no links given")]
    NoLinks,
    #[error("bad clock: {0}")]
    Clock(String),
}

/// Counters over all links.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Datagrams received.
    pub rx_datagrams: u64,
    /// Frames decoded.
    pub rx_frames: u64,
    /// Bad bytes, truncated frames, bad CRCs, undecodable payloads (dropped).
    pub rx_malformed: u64,
    /// CRC-valid frames of an unknown message id (dropped).
    pub rx_unknown: u64,
    /// MAVLink 1 frames (dropped: this vehicle speaks MAVLink 2).
    pub rx_v1: u64,
    /// Datagrams dropped by injected loss.
    pub rx_fault_dropped: u64,
    /// Frames sent.
    pub tx_frames: u64,
    /// Frames dropped by injected loss.
    pub tx_fault_dropped: u64,
    /// Frames sent twice by injected duplication.
    pub tx_duplicated: u64,
    /// Frames delayed by injected delay or jitter.
    pub tx_delayed: u64,
    /// Send errors (socket full or unreachable).
    pub tx_errors: u64,
    /// Lockstep: ODOMETRY answered in time.
    pub lockstep_answers: u64,
    /// Lockstep: wall-clock timeouts waiting for an answer.
    pub lockstep_timeouts: u64,
    /// The vehicle's protocol counters.
    pub proto: ProtoStats,
}

/// What the vehicle is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleStatus {
    pub armed: bool,
    pub mode: Mode,
    pub failsafe: bool,
    pub landed: bool,
}

#[derive(Debug, Clone)]
struct Shared {
    time_us: u64,
    truth: Measurement,
    mass_kg: f64,
    stats: ServerStats,
    status: VehicleStatus,
}

/// A running server.
pub struct ServerHandle {
    addrs: Vec<SocketAddr>,
    shared: Arc<Mutex<Shared>>,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl ServerHandle {
    /// Local address of each link, in the order given.
    pub fn local_addrs(&self) -> Vec<SocketAddr> {
        self.addrs.clone()
    }

    fn read<T>(&self, f: impl FnOnce(&Shared) -> T) -> T {
        f(&self.shared.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Simulation time since boot, us.
    pub fn sim_time_us(&self) -> u64 {
        self.read(|s| s.time_us)
    }

    /// Noise-free vehicle state.
    pub fn truth(&self) -> Measurement {
        self.read(|s| s.truth)
    }

    /// True current mass, kg.
    pub fn mass_kg(&self) -> f64 {
        self.read(|s| s.mass_kg)
    }

    pub fn stats(&self) -> ServerStats {
        self.read(|s| s.stats.clone())
    }

    pub fn status(&self) -> VehicleStatus {
        self.read(|s| s.status)
    }

    /// Stop the server and wait for it.
    pub async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            let _ = task.await;
        }
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        if let Some(task) = &self.task {
            task.abort();
        }
    }
}

/// Frames are packed into datagrams up to this size (PX4 packs too; every
/// MAVLink receiver splits them).
const MAX_DATAGRAM: usize = 1200;
struct Inbound {
    link: usize,
    from: SocketAddr,
    decoded: Decoded,
}

struct LinkIo {
    socket: Arc<UdpSocket>,
    /// Frames not yet sent: packed several to a datagram, as PX4 does.
    pending: Vec<u8>,
    peer: Option<SocketAddr>,
    mode: LinkMode,
    seq: u8,
    faults: LinkFaults,
    rng: ChaCha8Rng,
}

/// Bind every link and start the vehicle on the caller's tokio runtime.
pub async fn spawn(scenario: Scenario, opts: ServerOptions) -> Result<ServerHandle, ServerError> {
    if opts.links.is_empty() {
        return Err(ServerError::NoLinks);
    }
    check_clock(&opts)?;
    let mut links = Vec::new();
    let mut addrs = Vec::new();
    for (i, url) in opts.links.iter().enumerate() {
        let (l, addr) = bind_link(i, url, opts.seed, scenario.link_faults).await?;
        links.push(l);
        addrs.push(addr);
    }
    let endpoint = Endpoint::new(&scenario, opts.seed, links.len());
    let shared = Arc::new(Mutex::new(Shared {
        time_us: 0,
        truth: endpoint.sim().truth(),
        mass_kg: endpoint.sim().mass_kg(),
        stats: ServerStats::default(),
        status: status_of(&endpoint),
    }));
    let (stop_tx, stop_rx) = oneshot::channel();
    let mut server = Server {
        endpoint,
        links,
        rx_buf: vec![0u8; 65_536],
        out_buf: Vec::with_capacity(64),
        stop: stop_rx,
        stopped: false,
        clock: opts.clock,
        idle_speed: opts.idle_speed,
        shared: shared.clone(),
        stats: ServerStats::default(),
        lockstep_link: None,
        consecutive_timeouts: 0,
        answered: true,
        queued: VecDeque::new(),
        anchor: None,
        buf: Vec::with_capacity(300),
    };
    tracing::info!(scenario = %scenario.name, links = ?opts.links, bound = ?addrs, clock = ?opts.clock, "irl-sitl up");
    let task = tokio::spawn(async move {
        server.run().await;
    });
    Ok(ServerHandle {
        addrs,
        shared,
        stop: Some(stop_tx),
        task: Some(task),
    })
}

/// The clock options make sense: a positive finite speed, a lockstep
/// timeout, a positive idle speed.
fn check_clock(opts: &ServerOptions) -> Result<(), ServerError> {
    let positive = |key: &str, x: f64| {
        Range::positive()
            .check(key, x, "")
            .map_err(|e| ServerError::Clock(format!("{} {}", e.key, e.reason)))
    };
    match opts.clock {
        ClockMode::Speed(x) => positive("speed", x)?,
        ClockMode::Lockstep { timeout } => {
            positive("lockstep timeout", timeout.as_secs_f64())?;
        }
    }
    positive("idle speed", opts.idle_speed)
}

/// Link `i` bound (`udpin`: its address; `udpout`: any port, the peer
/// known), with its own fault RNG stream.
async fn bind_link(
    i: usize,
    url: &str,
    seed: u64,
    faults: LinkFaults,
) -> Result<(LinkIo, SocketAddr), ServerError> {
    let parsed = LinkUrl::parse(url)?;
    let bind_addr: SocketAddr = match parsed.mode {
        LinkMode::UdpIn => parsed.addr,
        LinkMode::UdpOut if parsed.addr.is_ipv4() => "0.0.0.0:0".parse().expect("addr"),
        LinkMode::UdpOut => "[::]:0".parse().expect("addr"),
    };
    let bind_addr = if parsed.mode == LinkMode::UdpOut && parsed.addr.ip().is_loopback() {
        SocketAddr::new(parsed.addr.ip(), 0)
    } else {
        bind_addr
    };
    let socket = UdpSocket::bind(bind_addr)
        .await
        .map_err(|source| link::LinkError::Bind {
            url: url.to_string(),
            source,
        })?;
    let addr = socket
        .local_addr()
        .map_err(|source| link::LinkError::Bind {
            url: url.to_string(),
            source,
        })?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(100 + i as u64);
    let link = LinkIo {
        socket: Arc::new(socket),
        pending: Vec::with_capacity(MAX_DATAGRAM + 300),
        peer: (parsed.mode == LinkMode::UdpOut).then_some(parsed.addr),
        mode: parsed.mode,
        seq: 0,
        faults,
        rng,
    };
    Ok((link, addr))
}

/// Send `l`'s packed frames as one datagram.
fn send_datagram(l: &mut LinkIo, stats: &mut ServerStats) {
    if l.pending.is_empty() {
        return;
    }
    if let Some(peer) = l.peer {
        if l.socket.try_send_to(&l.pending, peer).is_err() {
            stats.tx_errors += 1;
        }
    }
    l.pending.clear();
}

/// Poll every link's socket for a datagram (registers the waker on all).
fn poll_recv_any(
    links: &[LinkIo],
    buf: &mut [u8],
    cx: &mut std::task::Context<'_>,
) -> std::task::Poll<(usize, SocketAddr, usize)> {
    for (i, l) in links.iter().enumerate() {
        loop {
            let mut rb = tokio::io::ReadBuf::new(buf);
            match l.socket.poll_recv_from(cx, &mut rb) {
                std::task::Poll::Ready(Ok(from)) => {
                    return std::task::Poll::Ready((i, from, rb.filled().len()))
                }
                // ICMP port unreachable from a silent udpout peer: poll again
                std::task::Poll::Ready(Err(e)) => {
                    tracing::trace!(link = i, error = %e, "recv error")
                }
                std::task::Poll::Pending => break,
            }
        }
    }
    std::task::Poll::Pending
}

/// An offboard setpoint's (time_boot_ms, target system, target component):
/// SET_ATTITUDE_TARGET and SET_POSITION_TARGET_LOCAL_NED both answer lockstep.
fn setpoint_stamp(m: &MavMessage) -> Option<(u32, u8, u8)> {
    match m {
        MavMessage::SET_ATTITUDE_TARGET(d) => {
            Some((d.time_boot_ms, d.target_system, d.target_component))
        }
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
            Some((d.time_boot_ms, d.target_system, d.target_component))
        }
        _ => None,
    }
}

fn status_of(e: &Endpoint) -> VehicleStatus {
    VehicleStatus {
        armed: e.sim().armed(),
        mode: e.mode(),
        failsafe: e.vehicle().failsafe(),
        landed: e.sim().landed(),
    }
}

struct Server {
    endpoint: Endpoint,
    links: Vec<LinkIo>,
    rx_buf: Vec<u8>,
    /// Reused queue of messages to send.
    out_buf: Vec<(usize, MavMessage)>,
    stop: oneshot::Receiver<()>,
    stopped: bool,
    clock: ClockMode,
    idle_speed: f64,
    shared: Arc<Mutex<Shared>>,
    stats: ServerStats,
    /// Lockstep: the link whose setpoint stream paces the clock.
    lockstep_link: Option<usize>,
    consecutive_timeouts: u32,
    /// Lockstep: the last ODOMETRY on the lockstep link has been answered.
    answered: bool,
    /// Lockstep: messages from the lockstep link, acted on at the next ODOMETRY instant.
    queued: VecDeque<(usize, MavHeader, MavMessage)>,
    /// Free-run anchor: (wall time, sim time) at which the current speed began.
    anchor: Option<(Instant, u64)>,
    buf: Vec<u8>,
}

impl Server {
    fn gated(&self) -> bool {
        match (self.clock, self.lockstep_link) {
            (ClockMode::Lockstep { .. }, Some(l)) => self.endpoint.odometry_enabled(l),
            _ => false,
        }
    }

    fn speed(&self) -> f64 {
        match self.clock {
            ClockMode::Speed(x) => x,
            ClockMode::Lockstep { .. } => self.idle_speed,
        }
    }

    fn check_stop(&mut self) -> bool {
        if !self.stopped {
            match self.stop.try_recv() {
                Err(oneshot::error::TryRecvError::Empty) => {}
                _ => self.stopped = true,
            }
        }
        self.stopped
    }

    async fn run(&mut self) {
        // Speak first on udpout links (PX4 sends its heartbeat right away).
        self.endpoint.publish_due();
        self.flush();
        let mut steps_since_yield = 0u32;
        loop {
            if !self.gated() || steps_since_yield == 0 {
                // gated, the lockstep link's input is acted on at ODOMETRY
                // instants anyway (read in `wait_for_answer`); other links are
                // read every 50 steps
                while let Some(ib) = self.try_recv_any() {
                    self.on_inbound(ib);
                }
            }
            if self.check_stop() {
                break;
            }
            let go_on = if self.gated() {
                self.lockstep_step(&mut steps_since_yield).await
            } else {
                self.free_run_step(&mut steps_since_yield).await
            };
            if !go_on {
                break;
            }
        }
        tracing::info!(time_us = self.endpoint.sim().time_us(), "irl-sitl stopped");
    }

    /// One lockstep physics step: at each ODOMETRY instant, wait for the
    /// answer to the last state and act on what the companion sent; then
    /// publish what is due (the new state and everything since the last one
    /// in one datagram). False: stop requested.
    async fn lockstep_step(&mut self, steps_since_yield: &mut u32) -> bool {
        self.anchor = None;
        self.endpoint.advance();
        self.after_advance();
        let boundary = self.endpoint.odometry_due(self.lockstep_link.unwrap_or(0));
        if boundary {
            if !self.answered {
                self.publish_shared();
                if !self.wait_for_answer().await {
                    return false;
                }
            }
            self.drain_queue();
        }
        self.endpoint.publish_due();
        let fresh = self.note_odometry();
        self.flush();
        if fresh {
            // the state and everything since the last one, in one datagram
            self.send_pending();
        }
        *steps_since_yield += 1;
        if boundary || *steps_since_yield % 10 == 0 {
            self.publish_shared();
        }
        if *steps_since_yield >= 50 {
            *steps_since_yield = 0;
            tokio::task::yield_now().await;
        }
        true
    }

    /// One free-running step: the plant advances while the wall clock
    /// (times the speed) is ahead of it, else waits for a datagram or the
    /// next step's time. False: stop requested.
    async fn free_run_step(&mut self, steps_since_yield: &mut u32) -> bool {
        self.drain_queue();
        let speed = self.speed();
        let now_wall = Instant::now();
        let (w0, s0) = *self
            .anchor
            .get_or_insert((now_wall, self.endpoint.sim().time_us()));
        // Integer nanoseconds and a rounding margin: at `wake` (below) the
        // target has reached the next step, so the step is taken. (Seconds
        // as f64 could land a nanosecond short of it at `wake`, and under a
        // paused test clock, which stands still while a task is ready,
        // that wait-and-recompute would repeat forever.)
        let target_us = s0 + ((now_wall - w0).as_nanos() as f64 * speed * 1e-3 + 1e-3) as u64;
        let dt = self.endpoint.sim().dt_us();
        if self.endpoint.sim().time_us() + dt <= target_us {
            self.endpoint.advance();
            self.after_advance();
            self.endpoint.publish_due();
            self.note_odometry();
            self.flush();
            *steps_since_yield += 1;
            if *steps_since_yield % 10 == 0 {
                self.publish_shared();
            }
            if *steps_since_yield >= 200 {
                *steps_since_yield = 0;
                tokio::task::yield_now().await;
            }
            return true;
        }
        *steps_since_yield = 0;
        self.publish_shared();
        let next_sim = self.endpoint.sim().time_us() + dt;
        let wake = w0 + Duration::from_nanos(((next_sim - s0) as f64 * 1e3 / speed).ceil() as u64);
        let links = &self.links;
        let buf = &mut self.rx_buf;
        let got = tokio::select! {
            biased;
            r = std::future::poll_fn(|cx| poll_recv_any(links, buf, cx)) => Some(r),
            _ = tokio::time::sleep_until(wake) => None,
            _ = &mut self.stop => { self.stopped = true; return false; }
        };
        if let Some(r) = got {
            let ib = self.inbound(r);
            self.on_inbound(ib);
        }
        true
    }

    /// Lockstep: wait until the last ODOMETRY is answered. False = stop requested.
    async fn wait_for_answer(&mut self) -> bool {
        let ClockMode::Lockstep { timeout } = self.clock else {
            return true;
        };
        let deadline = Instant::now() + timeout;
        while !self.answered {
            let links = &self.links;
            let buf = &mut self.rx_buf;
            tokio::select! {
                biased;
                r = std::future::poll_fn(|cx| poll_recv_any(links, buf, cx)) => {
                    let ib = self.inbound(r);
                    self.on_inbound(ib);
                }
                _ = tokio::time::sleep_until(deadline) => {
                    self.stats.lockstep_timeouts += 1;
                    self.consecutive_timeouts += 1;
                    tracing::debug!(time_us = self.endpoint.sim().time_us(), "lockstep timeout");
                    if self.consecutive_timeouts >= 2 {
                        tracing::info!("lockstep released: companion silent");
                        self.lockstep_link = None;
                    }
                    self.answered = true;
                    return true;
                }
                _ = &mut self.stop => { self.stopped = true; return false; }
            }
        }
        true
    }

    /// A received datagram, split into frames.
    fn inbound(&self, (link, from, n): (usize, SocketAddr, usize)) -> Inbound {
        Inbound {
            link,
            from,
            decoded: link::decode_datagram(&self.rx_buf[..n]),
        }
    }

    /// One waiting datagram from any link, without blocking.
    fn try_recv_any(&mut self) -> Option<Inbound> {
        for (i, l) in self.links.iter().enumerate() {
            loop {
                match l.socket.try_recv_from(&mut self.rx_buf) {
                    Ok((n, from)) => return Some(self.inbound((i, from, n))),
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    // ICMP port unreachable from a silent udpout peer: next datagram
                    Err(e) => tracing::trace!(link = i, error = %e, "recv error"),
                }
            }
        }
        None
    }

    /// Send every link's packed frames.
    fn send_pending(&mut self) {
        for l in &mut self.links {
            send_datagram(l, &mut self.stats);
        }
    }

    fn after_advance(&mut self) {
        for c in self.endpoint.take_link_fault_changes() {
            for (i, l) in self.links.iter_mut().enumerate() {
                if c.link.is_none() || c.link == Some(i) {
                    l.faults = c.faults;
                    tracing::info!(link = i, faults = ?c.faults, "link faults switched");
                }
            }
        }
    }

    /// After publishing: a fresh ODOMETRY on the lockstep link awaits its
    /// answer. True when one was just published.
    fn note_odometry(&mut self) -> bool {
        if let Some(l) = self.lockstep_link {
            if self.endpoint.last_odometry_us(l) == Some(self.endpoint.sim().time_us()) {
                self.answered = false;
                return true;
            }
        }
        false
    }

    fn drain_queue(&mut self) {
        while let Some((link, h, m)) = self.queued.pop_front() {
            self.endpoint.handle(link, &h, &m);
        }
    }

    fn on_inbound(&mut self, ib: Inbound) {
        let l = &mut self.links[ib.link];
        if link::incoming_lost(&l.faults, &mut l.rng) {
            self.stats.rx_fault_dropped += 1;
            return;
        }
        if l.mode == LinkMode::UdpIn {
            l.peer = Some(ib.from);
        }
        self.stats.rx_datagrams += 1;
        self.stats.rx_malformed += ib.decoded.malformed;
        self.stats.rx_unknown += ib.decoded.unknown;
        self.stats.rx_v1 += ib.decoded.v1;
        let lockstep = matches!(self.clock, ClockMode::Lockstep { .. });
        for (h, m) in ib.decoded.messages {
            self.stats.rx_frames += 1;
            if lockstep {
                if let Some((time_boot_ms, target_system, target_component)) = setpoint_stamp(&m) {
                    let for_us = (target_system == 0 || target_system == self.endpoint.system_id())
                        && (target_component == 0 || target_component == COMPONENT_ID);
                    if for_us {
                        if self.lockstep_link != Some(ib.link) {
                            tracing::info!(link = ib.link, "lockstep engaged");
                            self.lockstep_link = Some(ib.link);
                            self.answered = true;
                            self.drain_queue();
                        }
                        self.consecutive_timeouts = 0;
                        let t = self.endpoint.last_odometry_us(ib.link).unwrap_or(0);
                        if !self.answered && time_boot_ms as u64 >= t / 1000 {
                            self.answered = true;
                            self.stats.lockstep_answers += 1;
                        }
                    }
                }
                if self.lockstep_link == Some(ib.link) && self.gated() {
                    self.queued.push_back((ib.link, h, m));
                    continue;
                }
            }
            self.endpoint.handle(ib.link, &h, &m);
        }
        // replies (acks, params) go out at once
        self.flush();
        self.send_pending();
        self.publish_shared();
    }

    fn flush(&mut self) {
        let sys = self.endpoint.system_id() as u32;
        let gated = self.gated();
        let speed = self.speed();
        let mut out = std::mem::take(&mut self.out_buf);
        self.endpoint.swap_out(&mut out);
        for (li, msg) in out.drain(..) {
            let l = &mut self.links[li];
            let Some(peer) = l.peer else { continue };
            let header = MavHeader {
                system_id: sys,
                component_id: COMPONENT_ID,
                sequence: l.seq,
            };
            l.seq = l.seq.wrapping_add(1);
            link::encode(header, &msg, &mut self.buf);
            let fate = link::outgoing_fate(&l.faults, &mut l.rng);
            if fate.copies == 0 {
                self.stats.tx_fault_dropped += 1;
                continue;
            }
            if fate.copies > 1 {
                self.stats.tx_duplicated += 1;
            }
            if fate.delay_ms > 0.0 {
                self.stats.tx_delayed += 1;
                // Delays are simulation time; the wall clock runs `speed` times slower.
                let wall_ms = if gated {
                    fate.delay_ms
                } else {
                    fate.delay_ms / speed
                };
                let due = Instant::now() + Duration::from_secs_f64(wall_ms * 1e-3);
                let socket = l.socket.clone();
                let bytes = self.buf.clone();
                let copies = fate.copies;
                tokio::spawn(async move {
                    tokio::time::sleep_until(due).await;
                    for _ in 0..copies {
                        let _ = socket.send_to(&bytes, peer).await;
                    }
                });
                self.stats.tx_frames += copies as u64;
                continue;
            }
            for _ in 0..fate.copies {
                if l.pending.len() + self.buf.len() > MAX_DATAGRAM {
                    send_datagram(l, &mut self.stats);
                }
                l.pending.extend_from_slice(&self.buf);
                self.stats.tx_frames += 1;
            }
        }
        self.out_buf = out;
        // free-running, every step's frames go out at once; in lockstep they
        // are held until the next ODOMETRY (sent before waiting for the answer)
        if !gated {
            self.send_pending();
        }
    }

    fn publish_shared(&mut self) {
        let mut s = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        s.time_us = self.endpoint.sim().time_us();
        s.truth = self.endpoint.sim().truth();
        s.mass_kg = self.endpoint.sim().mass_kg();
        s.stats = self.stats.clone();
        s.stats.proto = self.endpoint.stats().clone();
        s.status = status_of(&self.endpoint);
    }
}
