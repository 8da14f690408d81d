//! Requests: a sequence of expression labels with optional durations or repeat counts.
//!
//! # Text form
//! ```text
//! request  = { space } item { space+ item } { space }
//! item     = label [ ":" duration | "*" count ]
//! label    = one or more characters other than white space, ':', '*' and '#'
//! duration = number unit        number = digits [ "." digits ] | "." digits
//! unit     = "s" (seconds) | "ms" (milliseconds) | "f" (output frames)
//! count    = digits, at least 1
//! ```
//! Examples: `neutral:1.5s smile talk:3s neutral`, `blink*2 idle:90f`, `talk:500ms`.
//!
//! - `label` alone plays one clip of the label once, from its first to its last frame.
//! - `label*N` plays N clips of the label back to back (the same clip may repeat: an explicit
//!   repeat loops even a non-loopable clip).
//! - `label:D` holds the label for exactly `round(D · fps)` output frames (`f` counts frames
//!   directly); see [`crate::planner`] for which frames count and how a clip loops or chains.
//!
//! Anything else is a [`GraphError::RequestSyntax`] with the 1-based character position.

use std::fmt;

use facecore::clip::Label;
use serde::{Deserialize, Serialize};

use crate::error::{GraphError, Result};

/// How long one request item lasts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Amount {
    /// One clip played once, first to last frame.
    Once,
    /// `N ≥ 1` clips played back to back.
    Repeat(u32),
    /// Exactly `round(s · fps)` output frames.
    Seconds(f64),
    /// Exactly this many output frames.
    Frames(usize),
}

impl fmt::Display for Amount {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Amount::Once => Ok(()),
            Amount::Repeat(n) => write!(f, "*{n}"),
            Amount::Seconds(s) => write!(f, ":{s}s"),
            Amount::Frames(n) => write!(f, ":{n}f"),
        }
    }
}

/// One item of a request.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RequestItem {
    /// The expression label.
    pub label: Label,
    /// How long.
    pub amount: Amount,
}

impl RequestItem {
    /// `label` played once through (a label button's click).
    #[must_use]
    pub fn once(label: Label) -> Self {
        RequestItem {
            label,
            amount: Amount::Once,
        }
    }
}

/// A sequence of request items, in playing order.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Request {
    /// The items.
    pub items: Vec<RequestItem>,
}

impl fmt::Display for Request {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, it) in self.items.iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{}{}", it.label, it.amount)?;
        }
        Ok(())
    }
}

fn label(s: &str) -> Result<Label> {
    Label::new(s).map_err(GraphError::from)
}

impl Request {
    /// An empty request; add items with [`Request::once`], [`Request::repeat`],
    /// [`Request::seconds`], [`Request::frames`] or [`Request::push`].
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends an item.
    #[must_use]
    pub fn push(mut self, label: Label, amount: Amount) -> Self {
        self.items.push(RequestItem { label, amount });
        self
    }

    /// Appends `label` played once.
    ///
    /// # Errors
    /// [`GraphError::Core`] for an invalid label.
    pub fn once(self, l: &str) -> Result<Self> {
        Ok(self.push(label(l)?, Amount::Once))
    }

    /// Appends `label` repeated `n` times.
    ///
    /// # Errors
    /// An invalid label, or `n == 0` ([`GraphError::InvalidConfig`]).
    pub fn repeat(self, l: &str, n: u32) -> Result<Self> {
        if n == 0 {
            return Err(GraphError::InvalidConfig {
                name: "repeat count",
                message: format!("'{l}' repeated 0 times: give a count of at least 1"),
            });
        }
        Ok(self.push(label(l)?, Amount::Repeat(n)))
    }

    /// Appends `label` held for `s` seconds.
    ///
    /// # Errors
    /// An invalid label, or a duration that is not finite and positive.
    pub fn seconds(self, l: &str, s: f64) -> Result<Self> {
        if !(s.is_finite() && s > 0.0) {
            return Err(GraphError::InvalidConfig {
                name: "duration",
                message: format!("'{l}' held for {s} s: give a finite positive duration"),
            });
        }
        Ok(self.push(label(l)?, Amount::Seconds(s)))
    }

    /// Appends `label` held for `n` output frames.
    ///
    /// # Errors
    /// An invalid label, or `n == 0`.
    pub fn frames(self, l: &str, n: usize) -> Result<Self> {
        if n == 0 {
            return Err(GraphError::InvalidConfig {
                name: "duration",
                message: format!("'{l}' held for 0 frames: give at least 1"),
            });
        }
        Ok(self.push(label(l)?, Amount::Frames(n)))
    }

    /// Number of items.
    #[must_use]
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether there is no item.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Parses the text form (see the module docs).
    ///
    /// # Errors
    /// [`GraphError::RequestSyntax`] with the 1-based character position of the problem;
    /// [`GraphError::EmptyRequest`] for blank text.
    pub fn parse(text: &str) -> Result<Self> {
        let chars: Vec<char> = text.chars().collect();
        let mut items = Vec::new();
        let mut i = 0;
        let err = |pos: usize, message: String| GraphError::RequestSyntax {
            position: pos + 1,
            message,
        };
        loop {
            while i < chars.len() && chars[i].is_whitespace() {
                i += 1;
            }
            if i >= chars.len() {
                break;
            }
            let start = i;
            while i < chars.len() && !is_special(chars[i]) {
                i += 1;
            }
            if i == start {
                return Err(err(i, format!("expected a label, found '{}'", chars[i])));
            }
            let name: String = chars[start..i].iter().collect();
            let label = label(&name).map_err(|e| err(start, e.to_string()))?;
            let amount = if i < chars.len() && chars[i] == ':' {
                i += 1;
                parse_duration(&chars, &mut i).map_err(|(p, m)| err(p, m))?
            } else if i < chars.len() && chars[i] == '*' {
                i += 1;
                let ds = i;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
                if ds == i {
                    return Err(err(
                        ds,
                        format!("expected a repeat count after '*' in '{name}*…', e.g. '{name}*2'"),
                    ));
                }
                let s: String = chars[ds..i].iter().collect();
                let n: u32 = s
                    .parse()
                    .map_err(|_| err(ds, format!("repeat count '{s}' is too large")))?;
                if n == 0 {
                    return Err(err(ds, "repeat count must be at least 1".into()));
                }
                Amount::Repeat(n)
            } else {
                Amount::Once
            };
            if i < chars.len() && !chars[i].is_whitespace() {
                let what = match chars[i] {
                    '#' => "'#' is not allowed in a request".to_string(),
                    ':' | '*' => format!(
                        "'{}' after a complete item: give either a duration (':') or a repeat count ('*'), not both",
                        chars[i]
                    ),
                    c => format!("unexpected '{c}': separate items with white space"),
                };
                return Err(err(i, what));
            }
            items.push(RequestItem { label, amount });
        }
        if items.is_empty() {
            return Err(GraphError::EmptyRequest);
        }
        Ok(Request { items })
    }
}

fn is_special(c: char) -> bool {
    c.is_whitespace() || c == ':' || c == '*' || c == '#'
}

/// Parses `number unit` at `*i`; errors carry a 0-based position.
fn parse_duration(chars: &[char], i: &mut usize) -> std::result::Result<Amount, (usize, String)> {
    let start = *i;
    while *i < chars.len() && (chars[*i].is_ascii_digit() || chars[*i] == '.') {
        *i += 1;
    }
    let num: String = chars[start..*i].iter().collect();
    if num.is_empty() {
        return Err((
            start,
            "expected a duration after ':', e.g. ':1.5s', ':500ms' or ':90f'".into(),
        ));
    }
    let us = *i;
    while *i < chars.len() && chars[*i].is_ascii_alphabetic() {
        *i += 1;
    }
    let unit: String = chars[us..*i].iter().collect();
    let value: f64 = num
        .parse()
        .ok()
        .filter(|_| num.matches('.').count() <= 1 && num != ".")
        .ok_or_else(|| (start, format!("'{num}' is not a number")))?;
    match unit.as_str() {
        "s" | "ms" => {
            let s = if unit == "ms" { value / 1000.0 } else { value };
            if !(s.is_finite() && s > 0.0) {
                return Err((start, format!("duration '{num}{unit}' must be positive")));
            }
            Ok(Amount::Seconds(s))
        }
        "f" => {
            if num.contains('.') {
                return Err((start, format!("a frame count must be whole, found '{num}'")));
            }
            let n: usize = num
                .parse()
                .map_err(|_| (start, format!("frame count '{num}' is too large")))?;
            if n == 0 {
                return Err((start, "a frame count must be at least 1".into()));
            }
            Ok(Amount::Frames(n))
        }
        "" => Err((
            us,
            format!("duration '{num}' needs a unit: '{num}s', '{num}ms' or '{num}f'"),
        )),
        u => Err((us, format!("unknown unit '{u}': use s, ms or f"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_example() {
        let r = Request::parse("  neutral:1.5s smile talk:3s blink*2 idle:90f x:250ms ").unwrap();
        let amounts: Vec<Amount> = r.items.iter().map(|i| i.amount).collect();
        assert_eq!(
            amounts,
            vec![
                Amount::Seconds(1.5),
                Amount::Once,
                Amount::Seconds(3.0),
                Amount::Repeat(2),
                Amount::Frames(90),
                Amount::Seconds(0.25),
            ]
        );
        assert_eq!(r.items[3].label.as_str(), "blink");
        // Display round-trips.
        assert_eq!(Request::parse(&r.to_string()).unwrap(), r);
    }

    fn pos(text: &str) -> usize {
        match Request::parse(text) {
            Err(GraphError::RequestSyntax { position, .. }) => position,
            other => panic!("expected a syntax error for {text:?}, got {other:?}"),
        }
    }

    #[test]
    fn errors_carry_positions() {
        assert_eq!(pos("neutral:1.5x"), 12);
        assert_eq!(pos("neutral:1.5"), 12);
        assert_eq!(pos("smile :1s"), 7);
        assert_eq!(pos("a:"), 3);
        assert_eq!(pos("blink*"), 7);
        assert_eq!(pos("blink*0"), 7);
        assert_eq!(pos("a:1s*2"), 5);
        assert_eq!(pos("a:0s"), 3);
        assert_eq!(pos("a:1.5f"), 3);
        assert_eq!(pos("a:1..2s"), 3);
        // Labels are safe folder names (ASCII letters, digits, `_ - .`): `ä` is refused where it
        // starts.
        assert_eq!(pos("ä #x"), 1);
        assert!(matches!(
            Request::parse("   "),
            Err(GraphError::EmptyRequest)
        ));
    }

    #[test]
    fn builder_matches_text() {
        let b = Request::new()
            .seconds("neutral", 1.5)
            .unwrap()
            .once("smile")
            .unwrap()
            .repeat("blink", 2)
            .unwrap()
            .frames("idle", 9)
            .unwrap();
        assert_eq!(
            b,
            Request::parse("neutral:1.5s smile blink*2 idle:9f").unwrap()
        );
        assert!(Request::new().repeat("a", 0).is_err());
        assert!(Request::new().seconds("a", f64::NAN).is_err());
        assert!(Request::new().once("a b").is_err());
    }
}
