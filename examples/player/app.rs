//! The player's window: the headless session shown with egui, and the controls that feed it
//! actions. Shared by `examples/player.rs` and the interaction tests.

use std::path::PathBuf;
use std::time::Instant;

use eframe::egui;
use egui::{Color32, Sense, Stroke, TextureHandle, TextureOptions, Vec2, pos2};
use examples::player::{Action, Session};
use faceblend::FrameTexels;

/// Seconds of schedule shown left of the play head on the timeline.
const TIMELINE_BEFORE_S: f64 = 4.0;
/// Seconds of schedule shown right of the play head on the timeline.
const TIMELINE_AFTER_S: f64 = 16.0;
/// Zoom per scroll point.
const ZOOM_PER_POINT: f64 = 1.0015;

/// The clock the window advances the session with.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(dead_code)] // `Fixed` drives the interaction tests.
pub enum Clock {
    /// Wall time between frames (the window).
    Real,
    /// A fixed step per frame, seconds (tests).
    Fixed(f64),
}

/// The window's state around a session.
pub struct PlayerApp<'p, 'a, S: FrameTexels + Send + Sync + 'static> {
    /// The headless core.
    pub session: Session<'p, 'a, S>,
    /// Text of the request field.
    pub request_text: String,
    /// The request field's parse or planning error, shown under it.
    pub request_error: Option<String>,
    /// The last message of a label button, a save, or a failed frame.
    pub note: Option<String>,
    /// Where `S` saves the view.
    pub save_dir: PathBuf,
    clock: Clock,
    last: Option<Instant>,
    texture: Option<TextureHandle>,
    rgba: Vec<u8>,
    saved: usize,
}

impl<S: FrameTexels + Send + Sync + 'static> std::fmt::Debug for PlayerApp<'_, '_, S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PlayerApp")
            .field("request_text", &self.request_text)
            .field("clock", &self.clock)
            .finish_non_exhaustive()
    }
}

impl<'p, 'a, S: FrameTexels + Clone + Send + Sync + 'static> PlayerApp<'p, 'a, S> {
    /// A window around `session`.
    pub fn new(session: Session<'p, 'a, S>, clock: Clock, save_dir: PathBuf) -> Self {
        Self {
            session,
            request_text: String::new(),
            request_error: None,
            note: None,
            save_dir,
            clock,
            last: None,
            texture: None,
            rgba: Vec::new(),
            saved: 0,
        }
    }

    fn act(&mut self, action: Action) {
        if let Err(e) = self.session.apply(&action) {
            self.note = Some(e.to_string());
        } else if matches!(action, Action::Play(_) | Action::Queue(_)) {
            self.note = None;
        }
    }

    fn save_png(&mut self) {
        let path = self.save_dir.join(format!(
            "player_{:06}_{}.png",
            self.session.head(),
            self.saved
        ));
        self.note = Some(
            match facecore::image::save_png(
                &path,
                self.session.image(),
                facecore::image::BitDepth::Eight,
            ) {
                Ok(()) => {
                    self.saved += 1;
                    format!("saved {}", path.display())
                }
                Err(e) => format!("could not save the view: {e}"),
            },
        );
    }

    /// One frame of the window: input, the session's tick, the panels.
    pub fn show(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        let dt = match self.clock {
            Clock::Fixed(dt) => dt,
            Clock::Real => {
                let now = Instant::now();
                let dt = self
                    .last
                    .map_or(0.0, |l| now.duration_since(l).as_secs_f64());
                self.last = Some(now);
                dt
            }
        };
        if !ctx.egui_wants_keyboard_input() {
            let (space, step, save, cut, reset) = ctx.input(|i| {
                (
                    i.key_pressed(egui::Key::Space),
                    i.key_pressed(egui::Key::ArrowRight) || i.key_pressed(egui::Key::Period),
                    i.key_pressed(egui::Key::S),
                    i.key_pressed(egui::Key::H),
                    i.key_pressed(egui::Key::R),
                )
            });
            if space {
                let playing = self.session.status().playing;
                self.act(if playing {
                    Action::Pause
                } else {
                    Action::Resume
                });
            }
            if step {
                self.act(Action::Step);
            }
            if cut {
                let on = !self.session.status().hard_cut;
                self.act(Action::HardCut(on));
            }
            if reset {
                self.act(Action::ResetView);
            }
            if save {
                self.save_png();
            }
        }
        if let Err(e) = self.session.tick(dt) {
            self.note = Some(format!("cannot show this frame: {e}"));
        }
        self.upload(&ctx);

        egui::Panel::left("controls")
            .resizable(false)
            .default_size(220.0)
            .show(ui, |ui| self.controls(ui));
        egui::Panel::bottom("timeline")
            .exact_size(64.0)
            .show(ui, |ui| self.timeline(ui));
        egui::CentralPanel::default().show(ui, |ui| self.viewport(ui));
        ctx.request_repaint();
    }

    fn upload(&mut self, ctx: &egui::Context) {
        self.session.rgba_into(&mut self.rgba);
        let (h, w, _) = self.session.image().dim();
        let img = egui::ColorImage::from_rgba_unmultiplied([w, h], &self.rgba);
        match &mut self.texture {
            Some(t) => t.set(img, TextureOptions::LINEAR),
            None => self.texture = Some(ctx.load_texture("view", img, TextureOptions::LINEAR)),
        }
    }

    fn controls(&mut self, ui: &mut egui::Ui) {
        ui.heading("Expressions");
        ui.label("click: play next · shift-click or +: queue");
        let labels = self.session.labels();
        for label in labels {
            ui.horizontal(|ui| {
                let b = ui.button(label.as_str());
                if b.clicked() {
                    let shift = ui.input(|i| i.modifiers.shift);
                    let name = label.as_str().to_string();
                    self.act(if shift {
                        Action::Queue(name)
                    } else {
                        Action::Play(name)
                    });
                }
                if ui
                    .small_button("+")
                    .on_hover_text(format!("queue {label}"))
                    .clicked()
                {
                    self.act(Action::Queue(label.as_str().to_string()));
                }
            });
        }
        let queue = self.session.queue();
        if !queue.is_empty() {
            let names: Vec<String> = queue.iter().map(|i| i.label.to_string()).collect();
            ui.label(format!("queued: {}", names.join(" ")));
        }
        ui.separator();
        ui.label("Request (e.g. neutral:1.5s smile talk:3s)");
        let field = ui.add(
            egui::TextEdit::singleline(&mut self.request_text)
                .hint_text("smile talk:2s")
                .desired_width(200.0),
        );
        let enter = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
        if ui.button("Play request").clicked() || enter {
            let text = self.request_text.trim().to_string();
            self.request_error = self
                .session
                .apply(&Action::Request(text))
                .err()
                .map(|e| e.to_string());
        }
        if let Some(e) = &self.request_error {
            ui.colored_label(Color32::from_rgb(230, 90, 80), e);
        }
        ui.separator();
        let st = self.session.status();
        ui.horizontal(|ui| {
            if ui
                .button(if st.playing { "Pause" } else { "Play" })
                .clicked()
            {
                self.act(if st.playing {
                    Action::Pause
                } else {
                    Action::Resume
                });
            }
            if ui.button("Step").on_hover_text("→ or .").clicked() {
                self.act(Action::Step);
            }
        });
        let mut speed = st.speed;
        if ui
            .add(egui::Slider::new(&mut speed, 0.1..=2.0).text("speed"))
            .changed()
        {
            self.act(Action::Speed(speed));
        }
        let mut cut = st.hard_cut;
        if ui
            .checkbox(&mut cut, "hard cut (no warp, no dissolve)")
            .on_hover_text("H")
            .changed()
        {
            self.act(Action::HardCut(cut));
        }
        ui.horizontal(|ui| {
            if ui
                .button("Reset view")
                .on_hover_text("R or double-click")
                .clicked()
            {
                self.act(Action::ResetView);
            }
            if ui.button("Save PNG").on_hover_text("S").clicked() {
                self.save_png();
            }
        });
        ui.label("drag: orbit · scroll: zoom · space: play/pause");
        let message = self
            .session
            .message()
            .map(str::to_string)
            .or(self.note.clone())
            .filter(|m| Some(m) != self.request_error.as_ref());
        if let Some(m) = message {
            ui.separator();
            ui.colored_label(Color32::from_rgb(240, 180, 80), m);
        }
    }

    fn viewport(&mut self, ui: &mut egui::Ui) {
        let Some(tex) = &self.texture else { return };
        let avail = ui.available_size();
        let [w, h] = tex.size();
        let scale = (avail.x / w as f32).min(avail.y / h as f32).max(0.1);
        let size = Vec2::new(w as f32 * scale, h as f32 * scale);
        let resp = ui
            .centered_and_justified(|ui| {
                ui.add(egui::Image::new((tex.id(), size)).sense(Sense::click_and_drag()))
            })
            .inner;
        if resp.dragged() {
            let d = resp.drag_delta() / scale;
            self.session.view_mut().drag(f64::from(d.x), f64::from(d.y));
        }
        if resp.double_clicked() {
            self.act(Action::ResetView);
        }
        if resp.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.session
                    .view_mut()
                    .zoom(ZOOM_PER_POINT.powf(f64::from(scroll)));
            }
        }
        let st = self.session.status();
        let text = format!(
            "{}  frame {}/{}  {:.1} ms  {:.0} fps{}{}",
            st.label,
            st.frame,
            st.frames,
            st.frame_time_ms,
            st.fps,
            if st.hard_cut { "  HARD CUT" } else { "" },
            if st.waiting { "  (registering…)" } else { "" }
        );
        let r = resp.rect;
        ui.painter().text(
            r.left_top() + Vec2::new(8.0, 6.0),
            egui::Align2::LEFT_TOP,
            text,
            egui::FontId::monospace(14.0),
            Color32::WHITE,
        );
    }

    fn timeline(&mut self, ui: &mut egui::Ui) {
        let fps = self.session.schedule().fps;
        let head = self.session.head();
        let before = (TIMELINE_BEFORE_S * fps) as usize;
        let from = head.saturating_sub(before);
        let to = from + ((TIMELINE_BEFORE_S + TIMELINE_AFTER_S) * fps) as usize;
        let (resp, painter) = ui.allocate_painter(ui.available_size(), Sense::click_and_drag());
        let r = resp.rect;
        let x_of = |k: usize| r.left() + (k - from) as f32 / (to - from) as f32 * r.width();
        painter.rect_filled(r, 2.0, Color32::from_gray(28));
        let band = |y0: f32, y1: f32| (r.top() + y0 * r.height(), r.top() + y1 * r.height());
        for b in self.session.timeline(from, to) {
            let (x0, x1) = (x_of(b.start), x_of(b.start + b.len));
            match &b.label {
                Some(l) => {
                    let (y0, y1) = band(0.1, 0.7);
                    let rect = egui::Rect::from_min_max(pos2(x0, y0), pos2(x1, y1));
                    painter.rect_filled(rect, 2.0, label_colour(l.as_str()));
                    painter.rect_stroke(
                        rect,
                        2.0,
                        Stroke::new(1.0, Color32::from_gray(15)),
                        egui::StrokeKind::Inside,
                    );
                    painter.with_clip_rect(rect).text(
                        pos2(x0 + 4.0, (y0 + y1) / 2.0),
                        egui::Align2::LEFT_CENTER,
                        l.as_str(),
                        egui::FontId::proportional(12.0),
                        Color32::BLACK,
                    );
                }
                None => {
                    let (y0, y1) = band(0.72, 0.92);
                    painter.rect_filled(
                        egui::Rect::from_min_max(pos2(x0, y0), pos2(x1, y1)),
                        1.0,
                        Color32::from_rgb(250, 210, 90),
                    );
                }
            }
        }
        let xh = x_of(head);
        painter.line_segment(
            [pos2(xh, r.top()), pos2(xh, r.bottom())],
            Stroke::new(2.0, Color32::WHITE),
        );
        if let Some(p) = resp.interact_pointer_pos()
            && (resp.clicked() || resp.dragged())
        {
            let t = ((p.x - r.left()) / r.width()).clamp(0.0, 1.0);
            let k = from + (t * (to - from) as f32) as usize;
            self.act(Action::Seek(k as f64 / fps));
        }
    }
}

/// A stable colour per label.
fn label_colour(label: &str) -> Color32 {
    let h = label.bytes().fold(2166136261u32, |h, b| {
        (h ^ u32::from(b)).wrapping_mul(16777619)
    });
    let c = |s: u32| 140 + ((h >> s) & 0x5f) as u8;
    Color32::from_rgb(c(0), c(8), c(16))
}

impl<S: FrameTexels + Clone + Send + Sync + 'static> eframe::App for PlayerApp<'_, '_, S> {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.show(ui);
    }
}
