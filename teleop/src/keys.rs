//! Keyboard teleop: keys to the same phone-like samples the page sends, so the station, its clutch and the
//! episode buttons behave the same whichever device drives them.
//!
//! The keyboard holds a virtual phone. A motion key moves it one step (terminals repeat a held key, so
//! holding a key moves steadily) with the clutch held in that key's mode: arm keys move the tool, base keys
//! the base. A terminal reports presses only, not releases, so the clutch stays held between presses: the
//! virtual phone moves only on a key, so it never drifts.
//!
//! | keys | arm | keys | base |
//! |---|---|---|---|
//! | w / s | forward / back | Up / Down | forward / back |
//! | a / d | left / right | Left / Right | left / right |
//! | r / f | up / down | , / . | turn left / right |
//! | q / e | yaw left / right | | |
//!
//! Space toggles the gripper, `[` / `]` open / close it a tenth; Enter starts an episode, `x` ends it, `n`
//! resets to the next scene; Backspace engages the e-stop and `u` resets it (then Enter starts again); Esc or
//! Ctrl-C quits.

use crate::clutch::{DevicePose, Mode};
use crate::station::{EpisodeAction, Sample};

/// One press moves the virtual phone this far (m); at a terminal's ~30 repeats/s, ~0.15 m/s held.
pub const STEP_M: f64 = 0.005;
/// One press turns it this much (rad), ~3 degrees.
pub const STEP_RAD: f64 = 0.05;

/// A key, as far as teleop cares (the terminal's key codes mapped by [`Key::of`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Char(char),
    Up,
    Down,
    Left,
    Right,
    Enter,
    Backspace,
    Esc,
    CtrlC,
}

impl Key {
    /// The key of a terminal key event (None for keys teleop does not use).
    pub fn of(event: &crossterm::event::KeyEvent) -> Option<Self> {
        use crossterm::event::{KeyCode, KeyModifiers};
        Some(match event.code {
            KeyCode::Char('c') if event.modifiers.contains(KeyModifiers::CONTROL) => Key::CtrlC,
            KeyCode::Char(c) => Key::Char(c.to_ascii_lowercase()),
            KeyCode::Up => Key::Up,
            KeyCode::Down => Key::Down,
            KeyCode::Left => Key::Left,
            KeyCode::Right => Key::Right,
            KeyCode::Enter => Key::Enter,
            KeyCode::Backspace => Key::Backspace,
            KeyCode::Esc => Key::Esc,
            _ => return None,
        })
    }
}

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeyAction {
    /// Move the virtual phone in `mode`: `translate` in WebXR `local` axes (x right, y up, z towards the
    /// operator), `yaw` about its up axis.
    Move {
        mode: Mode,
        translate: [f64; 3],
        yaw: f64,
    },
    ToggleGripper,
    Gripper(f64),
    Episode(EpisodeAction),
    /// Engage (true) or reset (false) the e-stop.
    EStop(bool),
    Quit,
}

/// The key map of the module's table.
pub fn action_of(key: Key) -> Option<KeyAction> {
    let step = |mode, axis: usize, dir: f64| {
        let mut translate = [0.0; 3];
        translate[axis] = dir * STEP_M;
        KeyAction::Move {
            mode,
            translate,
            yaw: 0.0,
        }
    };
    let turn = |mode, dir: f64| KeyAction::Move {
        mode,
        translate: [0.0; 3],
        yaw: dir * STEP_RAD,
    };
    Some(match key {
        Key::Char('w') => step(Mode::Arm, 2, -1.0),
        Key::Char('s') => step(Mode::Arm, 2, 1.0),
        Key::Char('a') => step(Mode::Arm, 0, -1.0),
        Key::Char('d') => step(Mode::Arm, 0, 1.0),
        Key::Char('r') => step(Mode::Arm, 1, 1.0),
        Key::Char('f') => step(Mode::Arm, 1, -1.0),
        Key::Char('q') => turn(Mode::Arm, 1.0),
        Key::Char('e') => turn(Mode::Arm, -1.0),
        Key::Up => step(Mode::Base, 2, -1.0),
        Key::Down => step(Mode::Base, 2, 1.0),
        Key::Left => step(Mode::Base, 0, -1.0),
        Key::Right => step(Mode::Base, 0, 1.0),
        Key::Char(',') => turn(Mode::Base, 1.0),
        Key::Char('.') => turn(Mode::Base, -1.0),
        Key::Char(' ') => KeyAction::ToggleGripper,
        Key::Char('[') => KeyAction::Gripper(-0.1),
        Key::Char(']') => KeyAction::Gripper(0.1),
        Key::Enter => KeyAction::Episode(EpisodeAction::Start),
        Key::Char('x') => KeyAction::Episode(EpisodeAction::End),
        Key::Char('n') => KeyAction::Episode(EpisodeAction::Reset),
        Key::Backspace => KeyAction::EStop(true),
        Key::Char('u') => KeyAction::EStop(false),
        Key::Esc | Key::CtrlC => KeyAction::Quit,
        Key::Char(_) => return None,
    })
}

/// The virtual phone the keys move, and the samples that tell the station.
#[derive(Debug, Clone)]
pub struct KeyPad {
    device: DevicePose,
    /// The mode the clutch holds, None before the first motion key (and after an episode button).
    mode: Option<Mode>,
    /// None until a gripper key: the robot's gripper stays as it is.
    gripper: Option<f64>,
}

impl Default for KeyPad {
    fn default() -> Self {
        Self {
            device: DevicePose {
                position: [0.0; 3],
                orientation: [0.0, 0.0, 0.0, 1.0],
            },
            mode: None,
            gripper: None,
        }
    }
}

impl KeyPad {
    /// The samples a key sends, in order. A motion key in a new mode first grips where the phone is (the
    /// clutch starts a grip at the sample that switches mode), then moves; an episode button lets go, as
    /// the station starts every episode from a fresh grip.
    pub fn press(&mut self, action: KeyAction) -> Vec<Sample> {
        let mut samples = Vec::new();
        match action {
            KeyAction::Move {
                mode,
                translate,
                yaw,
            } => {
                if self.mode != Some(mode) {
                    self.mode = Some(mode);
                    samples.push(self.sample());
                }
                for (p, d) in self.device.position.iter_mut().zip(translate) {
                    *p += d;
                }
                self.device.orientation = turn_about_up(self.device.orientation, yaw);
                samples.push(self.sample());
            }
            KeyAction::ToggleGripper => {
                let closed = self.gripper.is_some_and(|g| g >= 0.5);
                self.gripper = Some(if closed { 0.0 } else { 1.0 });
                samples.push(self.sample());
            }
            KeyAction::Gripper(delta) => {
                let from = self.gripper.unwrap_or(0.0);
                self.gripper = Some((from + delta).clamp(0.0, 1.0));
                samples.push(self.sample());
            }
            KeyAction::Episode(_) | KeyAction::EStop(_) => {
                self.mode = None;
                self.gripper = None;
            }
            KeyAction::Quit => {}
        }
        samples
    }

    /// The sample that says where things are now (sent steadily, so the daemons' watchdogs see a live
    /// operator while no key is pressed).
    pub fn sample(&self) -> Sample {
        Sample {
            mode: self.mode.unwrap_or(Mode::Arm),
            clutch: self.mode.is_some(),
            device: self.device,
            // NaN: no gripper target (the station keeps the robot's).
            gripper: self.gripper.unwrap_or(f64::NAN),
        }
    }
}

/// `q` (x, y, z, w) turned by `yaw` about the WebXR up axis (y).
fn turn_about_up(q: [f64; 4], yaw: f64) -> [f64; 4] {
    let (s, c) = (yaw / 2.0).sin_cos();
    // (0, s, 0, c) * q, Hamilton product.
    let [x, y, z, w] = q;
    [c * x + s * z, c * y + s * w, c * z - s * x, c * w - s * y]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clutch::{Clutch, Targets};

    fn targets() -> Targets {
        Targets {
            base: [0.0, 0.0, 0.0],
            tool: urdf::Pose {
                position: [0.5, 0.0, 0.3],
                quaternion: [1.0, 0.0, 0.0, 0.0],
            },
            gripper: 0.0,
        }
    }

    /// Feeds the pad's samples through a clutch from `start` (the robot holding what it is told).
    fn drive(pad: &mut KeyPad, keys: &[Key], start: Targets) -> Targets {
        let mut clutch = Clutch::default();
        let mut now = start;
        for key in keys {
            for s in pad.press(action_of(*key).unwrap()) {
                now = clutch.update(s.mode, s.clutch, s.device, now, now.base);
                if s.gripper.is_finite() {
                    now.gripper = s.gripper;
                }
            }
        }
        now
    }

    #[test]
    fn arm_keys_move_the_tool_a_step_per_press_in_the_robot_frame() {
        let mut pad = KeyPad::default();
        let w = Key::Char('w');
        let t = drive(
            &mut pad,
            &[w, w, w, w, Key::Char('r'), Key::Char('r')],
            targets(),
        );
        // Forward is robot +x, up is +z; the base stays.
        assert!(
            (t.tool.position[0] - (0.5 + 4.0 * STEP_M)).abs() < 1e-9,
            "{t:?}"
        );
        assert!(
            (t.tool.position[2] - (0.3 + 2.0 * STEP_M)).abs() < 1e-9,
            "{t:?}"
        );
        assert!(t.tool.position[1].abs() < 1e-9);
        assert_eq!(t.base, [0.0; 3]);
    }

    #[test]
    fn switching_to_the_base_moves_the_base_and_keeps_the_arm_steps() {
        let mut pad = KeyPad::default();
        let keys = [Key::Char('d'), Key::Up, Key::Up, Key::Char(','), Key::Left];
        let t = drive(&mut pad, &keys, targets());
        // d: one step right (robot -y) for the tool; Up twice: base forward; Left: base left (+y) after
        // turning left by one step.
        assert!((t.base[0] - 2.0 * STEP_M).abs() < 1e-9, "{t:?}");
        assert!((t.base[2] - STEP_RAD).abs() < 1e-9, "{t:?}");
        assert!(t.base[1] > 0.0, "{t:?}");
    }

    #[test]
    fn the_gripper_toggles_and_steps_within_its_range() {
        let mut pad = KeyPad::default();
        assert!(
            pad.sample().gripper.is_nan(),
            "no gripper target before a gripper key"
        );
        let g = |pad: &mut KeyPad, key| pad.press(action_of(key).unwrap())[0].gripper;
        assert_eq!(g(&mut pad, Key::Char(' ')), 1.0);
        assert_eq!(g(&mut pad, Key::Char(']')), 1.0);
        assert!((g(&mut pad, Key::Char('[')) - 0.9).abs() < 1e-12);
        assert_eq!(g(&mut pad, Key::Char(' ')), 0.0);
        assert_eq!(g(&mut pad, Key::Char('[')), 0.0);
    }

    #[test]
    fn episode_keys_release_the_clutch_and_quit_keys_quit() {
        let mut pad = KeyPad::default();
        pad.press(action_of(Key::Char('w')).unwrap());
        assert!(pad.sample().clutch);
        assert_eq!(
            action_of(Key::Enter),
            Some(KeyAction::Episode(EpisodeAction::Start))
        );
        assert!(pad.press(KeyAction::Episode(EpisodeAction::End)).is_empty());
        assert!(
            !pad.sample().clutch,
            "a new episode starts from a fresh grip"
        );
        assert_eq!(action_of(Key::CtrlC), Some(KeyAction::Quit));
        assert_eq!(action_of(Key::Char('z')), None);
    }
}
