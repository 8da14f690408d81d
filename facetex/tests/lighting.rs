//! Lighting normalisation on the synthetic actor: the fitted gain between two clips' true
//! textures is the ratio of their true lights, although the expressions differ.

use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facetex::ndarray::Array2;
use facetex::{LightingConfig, LightingGain};

#[test]
fn the_gain_between_clips_is_the_ratio_of_their_lights() {
    let actor = SyntheticActor::new(SyntheticConfig::small()).expect("actor");
    let size = 96;
    let reference_frame = actor.clips[0].first;
    let reference = actor.texture(reference_frame, size);
    let all = Array2::from_elem((size, size), true);
    let l0 = actor.lighting(reference_frame);
    let mut checked = 0;
    for clip in actor.clips.iter().skip(1) {
        // The middle of the clip: its expression is far from the reference's neutral face.
        let f = (clip.first + clip.last) / 2;
        let light = actor.lighting(f);
        let texture = actor.texture(f, size);
        let g =
            LightingGain::estimate(&reference, &all, &texture, &all, &LightingConfig::default())
                .expect("fit");
        for k in 0..3 {
            let want = l0[k] / light[k];
            assert!(
                (g.gains()[k] - want).abs() < 0.01 * want,
                "{}: gain {:?}, lights {l0:?} / {light:?}",
                clip.label,
                g.gains()
            );
        }
        if (0..3).any(|k| (light[k] - l0[k]).abs() > 0.03) {
            checked += 1;
        }
    }
    // The actor's lights really differ between clips, so the test can fail.
    assert!(checked >= 2, "only {checked} clips under another light");
}
