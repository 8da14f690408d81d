//! The picture of a transition that a person looks at to judge it: frames across a window,
//! the hard cut (top row) against the blended transition (bottom row), the head rendered from
//! the front ([`facecore::render`]).

use facecore::image::{Image, side_by_side, stacked};
use facecore::render::{RenderOptions, Renderer, View};
use facecore::{FrameSource, Pose, TriMesh};

use crate::error::Result;
use crate::player::SchedulePlayer;

/// Pixels between the pictures of [`transition_picture`].
const GAP: usize = 4;

/// Frames across transition `index` of the player's schedule, `columns` of them from the
/// window's first frame to its last, each rendered at `size²` pixels from the front
/// ([`View::front`]) with the head at `pose`, jaw closed (the blendshape weights cleared, so
/// only the texture changes). Top row: a hard cut at the middle of the window (the outgoing
/// clip's frames before it, the incoming clip's after). Bottom row: the player's blended
/// frames. `None` when the schedule has no such transition.
///
/// # Errors
/// The player's errors for a frame it cannot make; the renderer's for a bad `size` or a mesh
/// it cannot draw.
pub fn transition_picture<S: FrameSource + Send + Sync + 'static>(
    player: &mut SchedulePlayer<S>,
    index: usize,
    mesh: &TriMesh,
    pose: &Pose,
    size: usize,
    columns: usize,
) -> Result<Option<Image>> {
    let Some(tr) = player.schedule().transitions.get(index).cloned() else {
        return Ok(None);
    };
    let pose = Pose {
        blend: Vec::new(),
        ..pose.clone()
    };
    let opts = RenderOptions {
        width: size,
        height: size,
        ..RenderOptions::default()
    };
    let columns = columns.max(1);
    let mut renderer = Renderer::new();
    let (mut cut_row, mut blend_row) = (Vec::new(), Vec::new());
    let mut blended = Image::zeros((1, 1, 3));
    for j in 0..columns {
        let step = (j * tr.len.saturating_sub(1)) / (columns - 1).max(1);
        let k = tr.start + step;
        let Some(recipe) = player.schedule().frames.get(k).cloned() else {
            continue;
        };
        player.frame_into(k, &mut blended)?;
        let cut = match &recipe.transition {
            Some(s) if 2 * j >= columns - 1 => player.clip_frame(s.incoming)?,
            _ => player.clip_frame(recipe.primary)?,
        };
        cut_row.push(renderer.render(mesh, &pose, &View::front(), &cut, &opts)?);
        blend_row.push(renderer.render(mesh, &pose, &View::front(), &blended, &opts)?);
    }
    let top = side_by_side(&cut_row.iter().collect::<Vec<_>>(), GAP);
    let bottom = side_by_side(&blend_row.iter().collect::<Vec<_>>(), GAP);
    Ok(Some(stacked(&[&top, &bottom], 2 * GAP)))
}
