//! The keyboard station in a terminal (`teleop keys`): raw mode, one key at a time through the key map
//! (`keys`), the pad's samples to the station, a steady sample while no key is pressed (the daemons'
//! watchdogs want a live operator), and a status line.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use crossterm::event::{self, Event, KeyEventKind};

use crate::keys::{action_of, Key, KeyAction, KeyPad};
use crate::station::Station;

/// The steady sample's period (the daemons' watchdog is 250 ms).
const KEEP_ALIVE: Duration = Duration::from_millis(50);

const HELP: &str = "arm: w/s fwd/back  a/d left/right  r/f up/down  q/e yaw | \
base: arrows move  ,/. turn | space gripper, [ ] open/close | \
Enter start, x end, n reset | Backspace E-STOP, u reset it | Esc quit";

/// Leaves raw mode however the loop ends.
struct RawMode;

impl RawMode {
    fn enter() -> Result<Self> {
        crossterm::terminal::enable_raw_mode()
            .context("teleop keys needs a terminal (stdin is not one)")?;
        Ok(Self)
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

/// Drives `station` from the keyboard until Esc, Ctrl-C or `stop`.
pub fn run(station: &mut Station, stop: &AtomicBool) -> Result<()> {
    let _raw = RawMode::enter()?;
    let mut out = std::io::stderr();
    // Raw mode: lines end in \r\n.
    write!(out, "{HELP}\r\n")?;
    let mut pad = KeyPad::default();
    let mut last_sample = Instant::now();
    let mut last_line = String::new();
    while !stop.load(Ordering::Relaxed) {
        let mut message = None;
        if event::poll(Duration::from_millis(20))? {
            if let Event::Key(key) = event::read()? {
                let action = (key.kind != KeyEventKind::Release)
                    .then(|| Key::of(&key))
                    .flatten()
                    .and_then(action_of);
                match action {
                    Some(KeyAction::Quit) => break,
                    Some(KeyAction::Episode(button)) => {
                        pad.press(KeyAction::Episode(button));
                        message = station.episode(button).err();
                    }
                    Some(KeyAction::EStop(engage)) => {
                        pad.press(KeyAction::EStop(engage));
                        let reason = "the operator's key";
                        message = station.estop(engage, reason).err().map(|e| e.to_string());
                    }
                    Some(other) => {
                        for sample in pad.press(other) {
                            message = station.sample(sample).err().map(|e| e.to_string());
                        }
                        last_sample = Instant::now();
                    }
                    None => {}
                }
            }
        }
        if last_sample.elapsed() >= KEEP_ALIVE {
            if let Err(e) = station.sample(pad.sample()) {
                message = Some(e.to_string());
            }
            last_sample = Instant::now();
        }
        let s = station.status();
        let line = format!(
            "{}{} (episode {}), clutch {}, {} commands sent{}",
            s.estop
                .as_ref()
                .map(|by| format!("E-STOP ENGAGED ({by}) | "))
                .unwrap_or_default(),
            s.episode,
            s.episode_index,
            if s.clutch { "held" } else { "free" },
            s.commands_sent,
            message.map(|m| format!(" | {m}")).unwrap_or_default()
        );
        if line != last_line {
            write!(out, "\r\x1b[2K{line}")?;
            out.flush()?;
            last_line = line;
        }
    }
    write!(out, "\r\n")?;
    Ok(())
}
