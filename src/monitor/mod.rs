//! `irl-pilot monitor URL`: the live view of the daemons' ground-station
//! telemetry (one panel per system id), and the keys that send them the
//! ground-station commands (docs/monitor.md). `--once` prints the same
//! words as plain text for scripts.
//!
//! - `model`: the fleet, built from frames alone (sans I/O, tested);
//! - `text`: the words, shared by the panels and `--once`;
//! - `ui`: the ratatui panels;
//! - `link`: the socket, multi-peer on `udpin`, signing with a key.

pub mod link;
pub mod model;
pub mod text;
mod ui;

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use mavlink::dialects::common::{MavCmd, MavMessage, COMMAND_LONG_DATA};
use tokio::sync::mpsc;

use crate::link::signing::SecretKey;
use crate::link::telemetry::COMPANION_COMPONENT_ID;
use link::{Frame, MonitorLink, MonitorSigning};
use model::Fleet;

/// A ground-station command, as the keys and `--command` name them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Action {
    /// MAV_CMD_USER_1: re-learn now.
    Relearn,
    /// MAV_CMD_USER_2 (param1 0): hand the vehicle back as configured.
    HandBack,
    /// MAV_CMD_USER_3 (param1 1): pause learning.
    Pause,
    /// MAV_CMD_USER_3 (param1 0): resume learning.
    Resume,
}

impl Action {
    /// The command and its param1 (src/pilot/commands.rs).
    pub fn command(self) -> (MavCmd, f32) {
        match self {
            Self::Relearn => (MavCmd::MAV_CMD_USER_1, 0.0),
            Self::HandBack => (MavCmd::MAV_CMD_USER_2, 0.0),
            Self::Pause => (MavCmd::MAV_CMD_USER_3, 1.0),
            Self::Resume => (MavCmd::MAV_CMD_USER_3, 0.0),
        }
    }
}

/// Options of `irl-pilot monitor`.
#[derive(Debug, Clone)]
pub struct MonitorOptions {
    /// The link: `udpin:0.0.0.0:14550` (the daemon's `link.gcs_url` sends
    /// there), or a router's `tcpout:` / `udpout:`.
    pub url: String,
    /// The signing key file (64 hex digits), as the daemon's `link.signing.key_file`.
    pub key_file: Option<PathBuf>,
    /// Print plain text after `duration` and exit (no terminal UI).
    pub once: bool,
    /// How long `--once` listens.
    pub duration: Duration,
    /// With `--once`: send this command and wait for its ACK.
    pub command: Option<Action>,
    /// The system id the command goes to (default: the first daemon heard).
    pub sysid: Option<u8>,
}

/// Runs the monitor until `q` (or, with `--once`, for its duration).
pub async fn run(opts: MonitorOptions) -> Result<()> {
    let signing = match &opts.key_file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("signing key {}", p.display()))?;
            let key = SecretKey::from_hex(&text)
                .map_err(|e| anyhow::anyhow!("signing key {}: {e}", p.display()))?;
            Some(MonitorSigning::new(key))
        }
        None => None,
    };
    let signed = signing.is_some();
    let link = MonitorLink::open(&opts.url, signing).await?;
    if let Some(a) = link.local_addr() {
        // Port 0 picks one: say which, for the daemon's `link.gcs_url`.
        eprintln!("monitor: listening on {a}");
    }
    let (tx, rx) = mpsc::channel(1024);
    let reader = tokio::spawn(read_frames(link.clone(), tx));
    let r = if opts.once {
        once(&opts, &link, rx).await
    } else {
        dashboard(&opts, &link, rx, signed).await
    };
    reader.abort();
    r
}

async fn read_frames(link: Arc<MonitorLink>, tx: mpsc::Sender<(Instant, Frame)>) {
    while let Ok(f) = link.recv().await {
        if tx.send((Instant::now(), f)).await.is_err() {
            return;
        }
    }
}

fn take(fleet: &mut Fleet, start: Instant, at: Instant, f: Frame) {
    let now = at.saturating_duration_since(start);
    match f {
        Frame::Message(h, m, bytes) => fleet.on_frame(now, &h, &m, bytes),
        Frame::Refused(sys) => fleet.on_refused(Some(sys)),
        Frame::Malformed => {}
    }
}

/// COMMAND_LONG of `action` to the daemon of system `sysid`.
pub fn command_message(sysid: u8, action: Action) -> MavMessage {
    let (command, param1) = action.command();
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: sysid,
        target_component: COMPANION_COMPONENT_ID,
        command,
        param1,
        ..Default::default()
    })
}

async fn send(
    link: &MonitorLink,
    fleet: &mut Fleet,
    now: Duration,
    sysid: u8,
    a: Action,
) -> Result<()> {
    link.send(sysid, &command_message(sysid, a)).await?;
    let (c, p1) = a.command();
    fleet.sent(now, sysid, c, p1);
    Ok(())
}

async fn once(
    opts: &MonitorOptions,
    link: &MonitorLink,
    mut rx: mpsc::Receiver<(Instant, Frame)>,
) -> Result<()> {
    let start = Instant::now();
    let end = start + opts.duration;
    let mut fleet = Fleet::default();
    let mut sent_to = None;
    loop {
        let got = tokio::time::timeout_at(end.into(), rx.recv()).await;
        let Ok(Some((at, f))) = got else { break };
        take(&mut fleet, start, at, f);
        if let (Some(a), None) = (opts.command, sent_to) {
            // Sent once the daemon flies (its learning telemetry is heard):
            // before that, every command is only TEMPORARILY_REJECTED.
            let flying = |s: &u8| fleet.vehicles.get(s).is_some_and(|v| v.phase().is_some());
            let target = match opts.sysid {
                Some(s) => Some(s).filter(flying),
                None => fleet.vehicles.keys().copied().find(flying),
            };
            if let Some(sys) = target {
                send(link, &mut fleet, at - start, sys, a).await?;
                sent_to = Some(sys);
            }
        }
        // A command's ACK ends the wait early.
        let acked = sent_to
            .and_then(|s| fleet.vehicles.get(&s))
            .and_then(|v| v.command.as_ref())
            .is_some_and(|c| c.ack.is_some());
        if acked {
            break;
        }
    }
    print!("{}", text::once(&fleet, start.elapsed()));
    if fleet.vehicles.is_empty() {
        bail!("no daemon heard on {} in {:?}", opts.url, opts.duration);
    }
    if let Some(a) = opts.command {
        let Some(sys) = sent_to else {
            bail!("{a:?}: system {:?} not heard", opts.sysid);
        };
        let acked = fleet.vehicles[&sys]
            .command
            .as_ref()
            .and_then(|c| c.ack)
            .is_some();
        if !acked {
            bail!("{a:?}: no COMMAND_ACK from system {sys}");
        }
    }
    Ok(())
}

#[allow(clippy::large_enum_variant)] // one at a time, never stored
enum Event {
    Frame(Instant, Frame),
    Key(crossterm::event::KeyEvent),
    Tick,
}

async fn dashboard(
    opts: &MonitorOptions,
    link: &MonitorLink,
    mut rx: mpsc::Receiver<(Instant, Frame)>,
    signed: bool,
) -> Result<()> {
    use crossterm::event::{KeyCode, KeyEventKind, KeyModifiers};
    let (ktx, mut krx) = mpsc::channel(64);
    // crossterm's reads block: a thread of their own.
    std::thread::spawn(move || loop {
        match crossterm::event::poll(Duration::from_millis(200)) {
            Ok(true) => match crossterm::event::read() {
                Ok(crossterm::event::Event::Key(k)) => {
                    if ktx.blocking_send(k).is_err() {
                        return;
                    }
                }
                Ok(_) => {}
                Err(_) => return,
            },
            Ok(false) => {
                if ktx.is_closed() {
                    return;
                }
            }
            Err(_) => return,
        }
    });
    let mut term = ratatui::init();
    let start = Instant::now();
    let mut fleet = Fleet::default();
    let mut selected = 0usize;
    let mut notice = String::new();
    let mut tick = tokio::time::interval(Duration::from_millis(250));
    let result = loop {
        let ev = tokio::select! {
            f = rx.recv() => match f {
                Some((at, f)) => Event::Frame(at, f),
                None => break Err(anyhow::anyhow!("{}: link closed", opts.url)),
            },
            k = krx.recv() => match k {
                Some(k) => Event::Key(k),
                None => break Ok(()),
            },
            _ = tick.tick() => Event::Tick,
        };
        match ev {
            Event::Frame(at, f) => {
                take(&mut fleet, start, at, f);
                continue; // drawn on the tick: frames come in bursts
            }
            Event::Key(k) if k.kind == KeyEventKind::Press => {
                let ids: Vec<u8> = fleet.vehicles.keys().copied().collect();
                let action = match k.code {
                    KeyCode::Char('q') | KeyCode::Esc => break Ok(()),
                    KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => {
                        break Ok(())
                    }
                    KeyCode::Left | KeyCode::BackTab => {
                        selected = selected.saturating_sub(1);
                        None
                    }
                    KeyCode::Right | KeyCode::Tab => {
                        selected = (selected + 1).min(ids.len().saturating_sub(1));
                        None
                    }
                    KeyCode::Char('r') => Some(Action::Relearn),
                    KeyCode::Char('h') => Some(Action::HandBack),
                    KeyCode::Char('p') => {
                        let paused = ids
                            .get(selected)
                            .and_then(|s| fleet.vehicles[s].command.as_ref())
                            .is_some_and(|c| Action::Pause.command() == (c.command, c.param1));
                        Some(if paused {
                            Action::Resume
                        } else {
                            Action::Pause
                        })
                    }
                    _ => None,
                };
                if let (Some(a), Some(&sys)) = (action, ids.get(selected)) {
                    notice = match send(link, &mut fleet, start.elapsed(), sys, a).await {
                        Ok(()) => format!("sent {a:?} to system {sys}"),
                        Err(e) => format!("{a:?}: {e}"),
                    };
                }
            }
            Event::Key(_) | Event::Tick => {}
        }
        let screen = ui::Screen {
            url: &opts.url,
            selected,
            now: start.elapsed(),
            notice: &notice,
            signed,
        };
        if let Err(e) = term.draw(|f| ui::draw(f, &fleet, &screen)) {
            break Err(e.into());
        }
    };
    ratatui::restore();
    result
}
