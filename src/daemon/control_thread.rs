//! The control thread: the vehicle link and the [`Pilot`], alone on an OS
//! thread with its own single-threaded runtime, so that the path from a
//! decoded state to its setpoint on the socket never waits behind a solve
//! (solver thread, lower priority), a log or checkpoint write (writer
//! thread) or the ground-station link (main runtime). It feeds the systemd
//! watchdog: a stuck control loop is a dead daemon.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use mavlink::dialects::common::MavMessage;
use tokio::sync::{mpsc, watch};

use crate::controller::SolveResult;
use crate::pilot::{Input, Output, Pilot, PilotReport};

use super::connection::{Link, LinkCounts, LinkSigning, Received};
use super::options::LatencyHistogram;
use super::solver::Solver;
use super::writer::Writer;

/// How long the pilot may go without an input: after this much silence it
/// gets a tick (its timers: stale state, retries, heartbeats). Every input
/// handed to the pilot re-arms it, so a 100 Hz state stream costs no extra
/// wake-ups; what is dropped before the pilot (a stranger's commands) does
/// not, so no flood can hold the stale-state failsafe off.
const TICK: Duration = Duration::from_millis(20);

/// What the control thread needs.
pub(super) struct ControlIo {
    pub(super) link: Link,
    pub(super) gcs: Option<mpsc::UnboundedSender<(u8, MavMessage)>>,
    /// Commands from the ground-station link.
    pub(super) gcs_in: Option<mpsc::UnboundedReceiver<(mavlink::MavHeader, MavMessage)>>,
    pub(super) writer: Writer,
    pub(super) checkpoint_path: PathBuf,
    pub(super) shutdown: watch::Receiver<bool>,
    pub(super) solve_inline: bool,
    pub(super) watchdog: Option<Duration>,
}

/// What the control thread leaves.
pub(super) struct ControlEnd {
    pub(super) report: PilotReport,
    pub(super) latency: LatencyHistogram,
    pub(super) link: LinkCounts,
}

struct Loop {
    io: ControlIo,
    pilot: Pilot,
    /// The pilot's clock: tokio's, which is the monotonic clock on a vehicle
    /// and simulated time under a paused test runtime (the fault and
    /// protocol tests fly the in-process SITL on it).
    t0: tokio::time::Instant,
    solver: Solver,
    solved_tx: mpsc::UnboundedSender<SolveResult>,
    latency: LatencyHistogram,
    last_watchdog: Instant,
    /// When the pilot last got an input (the tick is due TICK after it).
    last_input: tokio::time::Instant,
}

impl Loop {
    fn now(&self) -> Duration {
        self.t0.elapsed()
    }

    /// Hands an input to the pilot and does what it says; `t_recv` is when
    /// the frame of a state was decoded (latency ends at its setpoint).
    async fn feed(&mut self, input: Input<'_>, t_recv: Option<Instant>) {
        self.last_input = tokio::time::Instant::now();
        let now = self.now();
        self.pilot.handle(now, input);
        let mut inline: Option<SolveResult> = None;
        while let Some(o) = self.pilot.poll_output() {
            let sysid = self.pilot.sysid();
            match o {
                Output::Setpoint(m) => {
                    self.io.link.send(sysid, &m).await;
                    if let Some(t) = t_recv {
                        self.latency.record(t.elapsed());
                    }
                }
                Output::Vehicle(m) => {
                    self.io.link.send(sysid, &m).await;
                }
                Output::Gcs(m) => {
                    if let Some(g) = &self.io.gcs {
                        let _ = g.send((sysid, m));
                    }
                }
                Output::AllLinks(m) => {
                    self.io.link.send(sysid, &m).await;
                    if let Some(g) = &self.io.gcs {
                        let _ = g.send((sysid, m));
                    }
                }
                Output::Record(r) => self.io.writer.record(r),
                Output::Checkpoint(bytes) => {
                    let p = self.io.checkpoint_path.clone();
                    self.io.writer.checkpoint(p, bytes);
                }
                Output::Solve(req) => {
                    if self.io.solve_inline {
                        inline = Some(req.solve());
                    } else {
                        self.solver.submit(*req, self.solved_tx.clone());
                    }
                }
            }
        }
        self.feed_watchdog();
        if let Some(r) = inline {
            // Lockstep only: the result lands before the next state.
            Box::pin(self.feed(Input::Solved(Box::new(r)), None)).await;
        }
    }

    fn feed_watchdog(&mut self) {
        if let Some(period) = self.io.watchdog {
            if self.last_watchdog.elapsed() >= period / 3 {
                let _ = sd_notify::notify(false, &[sd_notify::NotifyState::Watchdog]);
                self.last_watchdog = Instant::now();
            }
        }
    }

    async fn run(mut self) -> ControlEnd {
        let (solved_tx, mut solved_rx) = mpsc::unbounded_channel();
        self.solved_tx = solved_tx;
        let tick = tokio::time::sleep(TICK);
        tokio::pin!(tick);
        let mut shutdown = self.io.shutdown.clone();
        let mut shutdown_open = true;
        // A link that failed for good is not read again (it would answer
        // every read at once with the same error).
        let mut link_open = true;
        // The vehicle's peer is pinned (`udpin`; the other transports have one peer).
        let mut pinned = false;
        let mut gcs_in = self.io.gcs_in.take();
        let link = self.io.link.clone();
        if *shutdown.borrow() {
            self.feed(Input::Shutdown, None).await;
        }
        while self.pilot.outcome().is_none() {
            tokio::select! {
                biased;
                r = link.recv(), if link_open => match r {
                    Ok(Received::Message(_, m)) if is_command(&m) && !link.last_from_vehicle_peer() => {
                        // A command on a `udpin` link from anyone but the
                        // pinned vehicle peer (its router) is not obeyed.
                        link.stats.foreign_peer.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    Ok(Received::Message(h, m)) => {
                        let t = Instant::now();
                        self.feed(Input::Vehicle(&h, &m), Some(t)).await;
                        if !pinned {
                            // The frame that chose the vehicle pins its peer.
                            if let Some((sys, comp, _)) = self.pilot.status().vehicle {
                                pinned = link.pin_vehicle((sys, comp));
                            }
                        }
                    }
                    Ok(Received::Malformed) => self.feed(Input::Tick, None).await,
                    Err(e) => {
                        link_open = false;
                        self.feed(Input::LinkClosed(e.to_string()), None).await;
                    }
                },
                g = recv_gcs(&mut gcs_in), if gcs_in.is_some() => match g {
                    Some((h, m)) => self.feed(Input::Gcs(&h, &m), None).await,
                    None => gcs_in = None,
                },
                r = solved_rx.recv() => if let Some(r) = r {
                    self.feed(Input::Solved(Box::new(r)), None).await;
                },
                c = shutdown.changed(), if shutdown_open => match c {
                    Ok(()) if *shutdown.borrow() => self.feed(Input::Shutdown, None).await,
                    Ok(()) => {}
                    Err(_) => shutdown_open = false,
                },
                _ = &mut tick => self.feed(Input::Tick, None).await,
            }
            tick.as_mut().reset(self.last_input + TICK);
        }
        let (report, rest) = self.pilot.finish();
        for o in rest {
            match o {
                Output::Record(r) => self.io.writer.record(r),
                Output::Checkpoint(bytes) => self
                    .io
                    .writer
                    .checkpoint(self.io.checkpoint_path.clone(), bytes),
                _ => {}
            }
        }
        ControlEnd {
            report,
            latency: self.latency,
            link: self.io.link.stats.snapshot(),
        }
    }
}

fn is_command(m: &MavMessage) -> bool {
    matches!(m, MavMessage::COMMAND_LONG(_) | MavMessage::COMMAND_INT(_))
}

async fn recv_gcs(
    rx: &mut Option<mpsc::UnboundedReceiver<(mavlink::MavHeader, MavMessage)>>,
) -> Option<(mavlink::MavHeader, MavMessage)> {
    match rx {
        Some(r) => r.recv().await,
        None => std::future::pending().await,
    }
}

type EndRx = tokio::sync::oneshot::Receiver<Result<ControlEnd, super::connection::LinkError>>;

/// Opens the vehicle link and runs the control loop until the pilot ends.
async fn open_and_run(
    url: String,
    signing: Option<LinkSigning>,
    pilot: Pilot,
    make_io: impl FnOnce(Link) -> ControlIo,
) -> Result<ControlEnd, super::connection::LinkError> {
    let link = Link::open_with(&url, signing).await?;
    let (solved_tx, _) = mpsc::unbounded_channel();
    let lp = Loop {
        io: make_io(link),
        pilot,
        t0: tokio::time::Instant::now(),
        solver: Solver::new(),
        solved_tx,
        latency: LatencyHistogram::new(),
        last_watchdog: Instant::now(),
        last_input: tokio::time::Instant::now(),
    };
    Ok(lp.run().await)
}

/// Starts the control thread; the link is opened on it, so its socket
/// belongs to the thread's own runtime. Resolves to the open error or, at
/// the end of the run, to what the thread leaves.
pub(super) fn spawn(
    url: String,
    signing: Option<LinkSigning>,
    cfg_priority: u8,
    cpu_dma_latency_us: Option<u32>,
    pilot: Pilot,
    make_io: impl FnOnce(Link) -> ControlIo + Send + 'static,
) -> Result<EndRx, std::io::Error> {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::Builder::new()
        .name("irl-control".into())
        .spawn(move || {
            // Held until the thread ends.
            let _qos = super::realtime::control_path_thread(cfg_priority, cpu_dma_latency_us);
            let rt = match tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
            {
                Ok(rt) => rt,
                Err(e) => {
                    let _ = tx.send(Err(super::connection::LinkError::Open { url, source: e }));
                    return;
                }
            };
            let _ = tx.send(rt.block_on(open_and_run(url, signing, pilot, make_io)));
        })?;
    Ok(rx)
}

/// The same control loop as a task on the caller's runtime: for a lockstep
/// SITL in the same process, where the simulator waits for every setpoint
/// and a thread of its own would only add two wake-ups to each round trip.
pub(super) fn spawn_local(
    url: String,
    signing: Option<LinkSigning>,
    pilot: Pilot,
    make_io: impl FnOnce(Link) -> ControlIo + Send + 'static,
) -> EndRx {
    let (tx, rx) = tokio::sync::oneshot::channel();
    tokio::spawn(async move {
        let _ = tx.send(open_and_run(url, signing, pilot, make_io).await);
    });
    rx
}
