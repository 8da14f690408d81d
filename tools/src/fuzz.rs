//! The fuzz harness: targets, their valid seed inputs, the mutator and the campaign loop.

use std::io::BufReader;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::time::Instant;

use facecore::image::{BitDepth, Image, decode_image, encode_png};
use facecore::synthetic::{SyntheticActor, SyntheticConfig};

/// A parser or loader under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// `facecore::obj::parse_obj` and the UV-layout check.
    Obj,
    /// `facecore::Rig::from_json_str`, camera names checked as the dataset does.
    Rig,
    /// `facecore::clip::parse_clip_annotations`.
    Clips,
    /// `facecore::dataset::parse_fiducials`.
    Fiducials,
    /// `facecore::pose::PoseFile::from_json_str`.
    Poses,
    /// `facegraph::Request::parse`.
    Request,
    /// `facetex::expansion::Mrf::read_text`.
    Mrf,
    /// `facecore::image::decode_image` (the header is checked before decoding).
    Png,
}

impl Target {
    /// Every target.
    pub const ALL: [Target; 8] = [
        Target::Obj,
        Target::Rig,
        Target::Clips,
        Target::Fiducials,
        Target::Poses,
        Target::Request,
        Target::Mrf,
        Target::Png,
    ];

    /// The target's name (as the example's `--target` takes it).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Target::Obj => "obj",
            Target::Rig => "rig",
            Target::Clips => "clips",
            Target::Fiducials => "fiducials",
            Target::Poses => "poses",
            Target::Request => "request",
            Target::Mrf => "mrf",
            Target::Png => "png",
        }
    }

    /// The target of a name.
    #[must_use]
    pub fn from_name(s: &str) -> Option<Target> {
        Target::ALL.into_iter().find(|t| t.name() == s)
    }

    /// Whether the target reads binary data (no text-level mutations).
    fn binary(self) -> bool {
        self == Target::Png
    }

    /// Runs the parser on `bytes`: `true` when it accepted the input, `false` when it refused
    /// it with an error. Panics are the harness's business.
    #[must_use]
    pub fn run(self, bytes: &[u8]) -> bool {
        let path = Path::new("<fuzz>");
        let text = || String::from_utf8_lossy(bytes);
        match self {
            Target::Obj => facecore::obj::parse_obj(&text(), path)
                .and_then(|m| facecore::obj::check_uv_layout(&m))
                .is_ok(),
            Target::Rig => facecore::Rig::from_json_str(&text(), path).is_ok_and(|rig| {
                rig.cameras.iter().all(|c| {
                    facecore::output::check_safe_name("camera name", &c.name).is_ok()
                        && facecore::limits::check_image_size(&c.name, c.width, c.height).is_ok()
                })
            }),
            Target::Clips => facecore::clip::parse_clip_annotations(&text()).is_ok(),
            Target::Fiducials => facecore::dataset::parse_fiducials(&text(), path).is_ok(),
            Target::Poses => facecore::pose::PoseFile::from_json_str(&text(), path, 1).is_ok(),
            Target::Request => facegraph::Request::parse(&text()).is_ok(),
            Target::Mrf => facetex::expansion::Mrf::read_text(BufReader::new(bytes)).is_ok(),
            Target::Png => decode_image(bytes, path, None).is_ok(),
        }
    }
}

/// A small deterministic generator: facecore's SplitMix64 ([`facecore::rand`]) drawing indices.
#[derive(Debug, Clone)]
pub struct Rng(facecore::rand::SplitMix64);

impl Rng {
    /// A generator from a seed.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Rng(facecore::rand::SplitMix64::new(seed))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// A number in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        self.0.below(n as u64) as usize
    }
}

/// Replacements for a number: the values that break naive parsers and solvers.
const HOSTILE_NUMBERS: [&str; 22] = [
    "NaN",
    "nan",
    "inf",
    "-inf",
    "infinity",
    "1e30",
    "-1e30",
    "1e309",
    "1e-320",
    "-1",
    "-0",
    "0",
    "4294967296",
    "18446744073709551616",
    "99999999999999999999",
    "9223372036854775807",
    "100000",
    "0.5",
    "",
    "+",
    "1e",
    "0x10",
];

/// Text that path-like or odd fields may receive.
const HOSTILE_TEXT: [&str; 12] = [
    "..", "../..", "/", "\\", "\u{feff}", "\u{0}", "é", "#", ":", "*", "\n", "\"",
];

/// Byte ranges of the numbers in `text` (digits with sign, point and exponent).
fn number_spans(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut i = 0;
    while i < text.len() {
        let c = text[i];
        if c.is_ascii_digit()
            || ((c == b'-' || c == b'.') && text.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            i += 1;
            while i < text.len()
                && (text[i].is_ascii_digit() || matches!(text[i], b'.' | b'e' | b'E' | b'-' | b'+'))
            {
                i += 1;
            }
            spans.push((start, i));
        } else {
            i += 1;
        }
    }
    spans
}

/// Byte ranges of the lines of `text` (without the newline).
fn line_spans(text: &[u8]) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = 0;
    for (i, &b) in text.iter().enumerate() {
        if b == b'\n' {
            spans.push((start, i));
            start = i + 1;
        }
    }
    if start < text.len() {
        spans.push((start, text.len()));
    }
    spans
}

/// One mutation of `buf` in place; `donor` is another valid input for splicing.
fn mutate_once(rng: &mut Rng, buf: &mut Vec<u8>, donor: &[u8], binary: bool) {
    let ops = if binary { 5 } else { 10 };
    match rng.below(ops) {
        0 if !buf.is_empty() => {
            let i = rng.below(buf.len());
            buf[i] ^= 1 << rng.below(8);
        }
        1 if !buf.is_empty() => {
            let i = rng.below(buf.len());
            buf[i] = rng.next_u64() as u8;
        }
        2 => {
            let n = rng.below(buf.len() + 1);
            buf.truncate(n);
        }
        3 if !donor.is_empty() => {
            // Splice: a piece of the donor over a piece of the buffer.
            let (a, b) = (rng.below(donor.len()), rng.below(donor.len()));
            let piece = &donor[a.min(b)..a.max(b)];
            let at = rng.below(buf.len() + 1);
            let end = (at + rng.below(piece.len() + 1)).min(buf.len());
            buf.splice(at..end, piece.iter().copied());
        }
        4 if buf.len() > 32 => {
            // Binary structure: a 4-byte big-endian field (PNG widths, lengths) set to a hostile value.
            let i = rng.below(buf.len() - 4);
            let v: u32 = match rng.below(4) {
                0 => u32::MAX,
                1 => 0,
                2 => 12_000,
                _ => 1 << 31,
            };
            buf[i..i + 4].copy_from_slice(&v.to_be_bytes());
        }
        5 => {
            let spans = number_spans(buf);
            if !spans.is_empty() {
                let (s, e) = spans[rng.below(spans.len())];
                let r = HOSTILE_NUMBERS[rng.below(HOSTILE_NUMBERS.len())];
                buf.splice(s..e, r.bytes());
            }
        }
        6 => {
            let lines = line_spans(buf);
            if !lines.is_empty() {
                let (s, e) = lines[rng.below(lines.len())];
                let line: Vec<u8> = buf[s..e].to_vec();
                let times = 1 + rng.below(3);
                for _ in 0..times {
                    buf.splice(s..s, line.iter().copied().chain([b'\n']));
                }
            }
        }
        7 => {
            let lines = line_spans(buf);
            if !lines.is_empty() {
                let (s, e) = lines[rng.below(lines.len())];
                buf.drain(s..(e + 1).min(buf.len()));
            }
        }
        8 => {
            let t = HOSTILE_TEXT[rng.below(HOSTILE_TEXT.len())];
            let at = rng.below(buf.len() + 1);
            buf.splice(at..at, t.bytes());
        }
        9 => {
            // A byte-order mark in front.
            buf.splice(0..0, "\u{feff}".bytes());
        }
        _ => {
            if !buf.is_empty() {
                let i = rng.below(buf.len());
                buf.remove(i);
            }
        }
    }
}

/// A mutated copy of one of `seeds` (1 to 4 mutations).
pub fn mutate(rng: &mut Rng, seeds: &[Vec<u8>], binary: bool, out: &mut Vec<u8>) {
    out.clear();
    if seeds.is_empty() {
        return;
    }
    out.extend_from_slice(&seeds[rng.below(seeds.len())]);
    let donor = &seeds[rng.below(seeds.len())];
    for _ in 0..1 + rng.below(4) {
        mutate_once(rng, out, donor, binary);
    }
}

/// A small OBJ: a cube with UVs, in several spellings (polygons, negative indices, comments).
fn obj_seeds() -> Vec<Vec<u8>> {
    let cube = "# cube\nv -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n\
vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n\
f 1/1 2/2 3/3 4/4\nf 5/1 8/4 7/3 6/2\nf 1/1 5/2 6/3 2/4\nf 2/1 6/2 7/3 3/4\nf 3/1 7/2 8/3 4/4\nf 5/1 1/2 4/3 8/4\n";
    let tri =
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nf -3/-3/1 -2/-2/1 -1/-1/1\n";
    let crlf = cube.replace('\n', "\r\n");
    vec![cube.into(), tri.into(), crlf.into_bytes()]
}

fn actor() -> Option<SyntheticActor> {
    SyntheticActor::new(SyntheticConfig::small().with_frames_per_clip(2)).ok()
}

fn rig_seeds(a: &SyntheticActor) -> Vec<Vec<u8>> {
    vec![a.rig.to_json_string().into_bytes()]
}

fn clip_seeds(a: &SyntheticActor) -> Vec<Vec<u8>> {
    vec![
        facecore::clip::format_clip_annotations(&a.clips).into_bytes(),
        b"neutral 0 9 # idle\n\nsmile 10 19\ntalk 20 29\n".to_vec(),
    ]
}

fn fiducial_seeds(a: &SyntheticActor) -> Vec<Vec<u8>> {
    let mut kf = a.keyframe(0);
    kf.points.truncate(8);
    let one = format!(
        "[{{\"frame\": 0, \"points\": [{}]}}]",
        kf.points
            .iter()
            .map(|p| format!(
                "{{\"camera\": \"{}\", \"vertex\": {}, \"uv\": [{}, {}]}}",
                p.camera, p.vertex, p.uv[0], p.uv[1]
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    vec![one.into_bytes()]
}

fn pose_seeds(a: &SyntheticActor) -> Vec<Vec<u8>> {
    let poses: Vec<_> = (0..3).map(|f| a.pose(f)).collect();
    let file = facecore::pose::PoseFile::from_poses(poses.iter().enumerate());
    let dir = std::env::temp_dir().join(format!("facereanim-fuzz-{}", std::process::id()));
    let path = dir.join("poses.json");
    let text = std::fs::create_dir_all(&dir)
        .ok()
        .and_then(|()| file.save(&path).ok())
        .and_then(|()| std::fs::read(&path).ok())
        .unwrap_or_default();
    let _ = std::fs::remove_dir_all(&dir);
    vec![text]
}

fn request_seeds() -> Vec<Vec<u8>> {
    [
        "neutral:1s smile talk:2s surprise neutral:1s",
        "blink*2 idle:90f",
        "talk:500ms",
        "  neutral:.5s   smile*3 ",
    ]
    .iter()
    .map(|s| s.as_bytes().to_vec())
    .collect()
}

fn mrf_seeds() -> Vec<Vec<u8>> {
    vec![
        b"# a chain of three nodes\n3 2 2\n0 1\n1 0\ninf 0.5\n0 1 0.5\n1 2 0.25\n".to_vec(),
        b"1 1 0\n0\n".to_vec(),
    ]
}

fn png_seeds() -> Vec<Vec<u8>> {
    let grey = Image::from_shape_fn((8, 6, 1), |(r, c, _)| (r * 6 + c) as f32 / 48.0);
    let rgb = Image::from_shape_fn((5, 7, 3), |(r, c, k)| ((r + c + k) % 4) as f32 / 3.0);
    [
        encode_png(&grey, BitDepth::Eight),
        encode_png(&rgb, BitDepth::Eight),
        encode_png(&rgb, BitDepth::Sixteen),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// The valid inputs a target's cases are mutated from.
#[must_use]
pub fn seeds(target: Target) -> Vec<Vec<u8>> {
    let a = match target {
        Target::Rig | Target::Clips | Target::Fiducials | Target::Poses => actor(),
        _ => None,
    };
    match (target, &a) {
        (Target::Obj, _) => obj_seeds(),
        (Target::Rig, Some(a)) => rig_seeds(a),
        (Target::Clips, Some(a)) => clip_seeds(a),
        (Target::Fiducials, Some(a)) => fiducial_seeds(a),
        (Target::Poses, Some(a)) => pose_seeds(a),
        (Target::Request, _) => request_seeds(),
        (Target::Mrf, _) => mrf_seeds(),
        (Target::Png, _) => png_seeds(),
        _ => Vec::new(),
    }
}

/// What a campaign found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Stats {
    /// Cases run.
    pub cases: u64,
    /// Cases the parser accepted.
    pub accepted: u64,
    /// Cases it refused with an error.
    pub refused: u64,
    /// Cases that panicked.
    pub panics: u64,
    /// The first panicking input and its message.
    pub first_panic: Option<(Vec<u8>, String)>,
    /// Seconds taken.
    pub seconds: f64,
}

/// Runs `cases` mutated inputs of `target` from `seed` (the same seed gives the same cases).
/// Panics are caught and counted; the panic hook is silenced for the campaign.
#[must_use]
pub fn fuzz(target: Target, cases: u64, seed: u64) -> Stats {
    let seeds = seeds(target);
    let mut rng = Rng::new(seed ^ (target as u64).wrapping_mul(0x9E37_79B9));
    let mut buf = Vec::new();
    let mut stats = Stats::default();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let started = Instant::now();
    for _ in 0..cases {
        mutate(&mut rng, &seeds, target.binary(), &mut buf);
        stats.cases += 1;
        match catch_unwind(AssertUnwindSafe(|| target.run(&buf))) {
            Ok(true) => stats.accepted += 1,
            Ok(false) => stats.refused += 1,
            Err(payload) => {
                stats.panics += 1;
                if stats.first_panic.is_none() {
                    let msg = payload
                        .downcast_ref::<&str>()
                        .map(|s| (*s).to_string())
                        .or_else(|| payload.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    stats.first_panic = Some((buf.clone(), msg));
                }
            }
        }
    }
    stats.seconds = started.elapsed().as_secs_f64();
    std::panic::set_hook(hook);
    stats
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_lines_are_found() {
        assert_eq!(
            number_spans(b"v 1.5 -2e3 x7"),
            vec![(2, 5), (6, 10), (12, 13)]
        );
        assert_eq!(
            line_spans(b"a\nbc\n\nd"),
            vec![(0, 1), (2, 4), (5, 5), (6, 7)]
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_cases() {
        let seeds = request_seeds();
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..100 {
            mutate(&mut a, &seeds, false, &mut x);
            mutate(&mut b, &seeds, false, &mut y);
            assert_eq!(x, y);
        }
    }
}
