//! Headless scripts: timed user actions, `"0s smile; 2s talk; 3.5s orbit 30"`.
//!
//! # Text form
//! ```text
//! script  = event { ";" event }          (empty events are skipped)
//! event   = time action
//! time    = number "s" | number "ms"      (session time, from the first frame shown)
//! action  = "queue" label                 shift-click on a label's button
//!         | "request" text                the request field (facegraph's grammar)
//!         | "orbit" degrees               drag: yaw by this much
//!         | "tilt" degrees                drag: pitch by this much
//!         | "zoom" factor                 scroll: distance times 1/factor
//!         | "reset"                       double-click: the default view
//!         | "pause" | "play" | "step"     the play controls
//!         | "speed" factor                playback speed (1 = real time)
//!         | "cut" ("on" | "off")          hard cut instead of warp + dissolve
//!         | "seek" seconds                click on the timeline at this schedule time
//!         | label                         click on a label's button (play it next)
//! ```
//! The words above are actions, so a label called `queue` can only be reached with `request`.

use crate::player::error::{PlayerError, Result};

/// One user action, as the window's controls produce it.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Play this label next (a click on its button).
    Play(String),
    /// Queue this label after the ones requested (a shift-click).
    Queue(String),
    /// A request in facegraph's text form, played next (the request field).
    Request(String),
    /// Turn the view by this many degrees of yaw and pitch (a drag).
    Orbit {
        /// Yaw, degrees.
        yaw_deg: f64,
        /// Pitch, degrees.
        pitch_deg: f64,
    },
    /// Move closer by this factor (a scroll; > 1 zooms in).
    Zoom(f64),
    /// Back to the default view (a double-click).
    ResetView,
    /// Stop the clock.
    Pause,
    /// Run the clock.
    Resume,
    /// Show the next frame (while paused).
    Step,
    /// Playback speed, 1 = real time.
    Speed(f64),
    /// `true`: hard cuts instead of warp and dissolve.
    HardCut(bool),
    /// Jump the play head to this schedule time in seconds.
    Seek(f64),
}

/// An action at a session time.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptEvent {
    /// Session time in seconds at which it happens.
    pub at_s: f64,
    /// What happens.
    pub action: Action,
}

/// Parses a script (see the module docs); events come back in time order (stable for equal
/// times).
///
/// # Errors
/// [`PlayerError::Script`] naming the event and what is expected.
pub fn parse_script(text: &str) -> Result<Vec<ScriptEvent>> {
    let mut events = Vec::new();
    for (i, raw) in text.split(';').enumerate() {
        let ev = raw.trim();
        if ev.is_empty() {
            continue;
        }
        let err = |message: String| PlayerError::Script {
            event: i + 1,
            text: ev.to_string(),
            message,
        };
        let (time, rest) = ev
            .split_once(char::is_whitespace)
            .ok_or_else(|| err("expected a time and an action, e.g. '2s smile'".into()))?;
        let at_s = parse_time(time).ok_or_else(|| {
            err(format!(
                "'{time}' is not a time: write seconds as '2s' or '2.5s', milliseconds as '500ms'"
            ))
        })?;
        let rest = rest.trim();
        let (word, arg) = match rest.split_once(char::is_whitespace) {
            Some((w, a)) => (w, a.trim()),
            None => (rest, ""),
        };
        let number = |what: &str| -> Result<f64> {
            arg.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| err(format!("'{word}' needs {what}, found '{arg}'")))
        };
        let no_arg = |a: Action| -> Result<Action> {
            if arg.is_empty() {
                Ok(a)
            } else {
                Err(err(format!("'{word}' takes no argument, found '{arg}'")))
            }
        };
        let action = match word {
            "queue" if !arg.is_empty() => Action::Queue(arg.to_string()),
            "queue" => return Err(err("'queue' needs a label".into())),
            "request" if !arg.is_empty() => Action::Request(arg.to_string()),
            "request" => return Err(err("'request' needs a request, e.g. 'smile talk:2s'".into())),
            "orbit" => Action::Orbit {
                yaw_deg: number("a number of degrees")?,
                pitch_deg: 0.0,
            },
            "tilt" => Action::Orbit {
                yaw_deg: 0.0,
                pitch_deg: number("a number of degrees")?,
            },
            "zoom" => {
                let f = number("a positive factor")?;
                if f <= 0.0 {
                    return Err(err(format!("'zoom' needs a positive factor, found {f}")));
                }
                Action::Zoom(f)
            }
            "speed" => {
                let f = number("a positive factor")?;
                if f <= 0.0 {
                    return Err(err(format!("'speed' needs a positive factor, found {f}")));
                }
                Action::Speed(f)
            }
            "seek" => {
                let s = number("a schedule time in seconds")?;
                if s < 0.0 {
                    return Err(err(format!("'seek' needs a time ≥ 0, found {s}")));
                }
                Action::Seek(s)
            }
            "cut" => match arg {
                "on" => Action::HardCut(true),
                "off" => Action::HardCut(false),
                _ => return Err(err(format!("'cut' takes 'on' or 'off', found '{arg}'"))),
            },
            "reset" => no_arg(Action::ResetView)?,
            "pause" => no_arg(Action::Pause)?,
            "play" => no_arg(Action::Resume)?,
            "step" => no_arg(Action::Step)?,
            label => no_arg(Action::Play(label.to_string()))?,
        };
        events.push(ScriptEvent { at_s, action });
    }
    events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
    Ok(events)
}

fn parse_time(t: &str) -> Option<f64> {
    let (num, scale) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1e-3)
    } else {
        (t.strip_suffix('s')?, 1.0)
    };
    let v: f64 = num.parse().ok()?;
    (v.is_finite() && v >= 0.0).then_some(v * scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses_in_order() {
        let s = parse_script("0s smile; 2s talk; 3.5s orbit 30").expect("test step");
        assert_eq!(
            s,
            vec![
                ScriptEvent {
                    at_s: 0.0,
                    action: Action::Play("smile".into())
                },
                ScriptEvent {
                    at_s: 2.0,
                    action: Action::Play("talk".into())
                },
                ScriptEvent {
                    at_s: 3.5,
                    action: Action::Orbit {
                        yaw_deg: 30.0,
                        pitch_deg: 0.0
                    }
                },
            ]
        );
    }

    #[test]
    fn events_sort_by_time_and_keep_order_on_ties() {
        let s = parse_script("2s b; 500ms queue a; 2s request x:1s y;;").expect("test step");
        let times: Vec<f64> = s.iter().map(|e| e.at_s).collect();
        assert_eq!(times, vec![0.5, 2.0, 2.0]);
        assert_eq!(s[1].action, Action::Play("b".into()));
        assert_eq!(s[2].action, Action::Request("x:1s y".into()));
    }

    #[test]
    fn bad_events_name_their_number() {
        for (text, event) in [
            ("0s smile; two talk", 2),
            ("0s zoom -1", 1),
            ("1s a; 2s cut maybe", 2),
            ("1s pause now", 1),
            ("3s", 1),
            ("1s queue", 1),
        ] {
            match parse_script(text) {
                Err(PlayerError::Script { event: e, .. }) => assert_eq!(e, event, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
