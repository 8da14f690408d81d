//! The builder's "mosaic first" per-frame path (only the cameras each texel needs are sampled,
//! colour mapped per sample) gives the same texture, bit for bit, as the full path: every
//! camera sampled into a whole layer, whole layers colour matched, then mosaic, fill, Poisson.

use facecore::ndarray::Array2;
use facecore::synthetic::{SyntheticActor, SyntheticConfig};
use facecore::{Image, Pose};
use facetex::colour::ColourMatch;
use facetex::facecore::Par;
use facetex::fill::{seen_mask_into, smooth_fill_into};
use facetex::mosaic::{PosedMesh, mosaic_from_layers_into, sample_layers_into, texel_labels_into};
use facetex::pipeline::seam_jump;
use facetex::visibility::{Visibility, VisibilityBuffers, compute_visibility_into};
use facetex::{NO_LABEL, PoissonConfig, SeamPoisson, TextureBuilder, TextureConfig};

const SIZE: usize = 128;

/// What the full path keeps from frame to frame.
struct FullPath<'a> {
    a: &'a SyntheticActor,
    cfg: &'a TextureConfig,
    poisson: &'a SeamPoisson,
    map: &'a facecore::TexelMap,
}

impl FullPath<'_> {
    /// The full path for one frame; `colour` is estimated on the first call and reused.
    fn frame(
        &self,
        pose: &Pose,
        images: &[Image],
        tri_labels: &[u16],
        colour: &mut Option<ColourMatch>,
    ) -> (Image, f64) {
        let FullPath {
            a,
            cfg,
            poisson,
            map,
        } = *self;
        let (mut bufs, mut vis) = (VisibilityBuffers::new(), Visibility::default());
        compute_visibility_into(
            &a.mesh,
            &a.rig,
            pose,
            &cfg.energy.visibility,
            &mut bufs,
            &mut vis,
        )
        .expect("visibility");
        let (mut layers, mut valid) = (Vec::new(), Vec::new());
        let at = PosedMesh {
            mesh: &a.mesh,
            map,
            rig: &a.rig,
            world: &bufs.world,
        };
        sample_layers_into(&at, &vis, images, Par::Rayon, &mut layers, &mut valid).expect("layers");
        let mut labels = Vec::new();
        texel_labels_into(map, tri_labels, &mut labels);
        let mut raw = Image::zeros((1, 1, 3));
        mosaic_from_layers_into(&layers, &labels, &mut raw).expect("mosaic");
        let raw_jump = seam_jump(&raw, &labels);
        let cm =
            colour.get_or_insert_with(|| ColourMatch::estimate(&layers, &valid).expect("colour"));
        let matched: Vec<Image> = layers
            .iter()
            .enumerate()
            .map(|(c, l)| {
                let mut o = Image::zeros((1, 1, 3));
                cm.apply_masked_into(c, l, &valid[c], &mut o);
                o
            })
            .collect();
        let mut mosaic = Image::zeros((1, 1, 3));
        mosaic_from_layers_into(&matched, &labels, &mut mosaic).expect("mosaic");
        let mut seen = Array2::from_elem((1, 1), false);
        seen_mask_into(&valid, &labels, &mut seen).expect("seen");
        let holes = map
            .tri
            .iter()
            .zip(seen.iter())
            .any(|(&t, &s)| t != facecore::NO_TRIANGLE && !s);
        let mut fill = mosaic.clone();
        if holes {
            smooth_fill_into(&mosaic, &seen, &mut fill).expect("fill");
        }
        let mut out = Image::zeros((1, 1, 3));
        poisson
            .conceal_into(&matched, &valid, &labels, &fill, &mut out)
            .expect("poisson");
        (out, raw_jump)
    }
}

#[test]
fn mosaic_first_equals_the_full_path() {
    let a = SyntheticActor::new(
        SyntheticConfig {
            triangles: 3_000,
            texture_size: SIZE,
            image_width: 240,
            image_height: 180,
            camera_gains: true,
            ..SyntheticConfig::default()
        }
        .with_frames_per_clip(3),
    )
    .expect("actor");
    let poses: Vec<Pose> = (0..3).map(|f| a.pose(f)).collect();
    for coarsening in [1, 2, 4] {
        let mut cfg = TextureConfig::default();
        cfg.poisson.coarsening = coarsening;
        let mut b = TextureBuilder::new(&a.mesh, &a.rig, SIZE, cfg.clone()).expect("builder");
        let labels = b
            .label_clip(&poses, |i| Ok(a.render(i)), |_| {})
            .expect("labels");
        let map = b.texel_map().clone();
        let poisson = SeamPoisson::new(
            &a.mesh,
            &map,
            &PoissonConfig {
                coarsening,
                ..cfg.poisson.clone()
            },
        )
        .expect("poisson");
        let mut colour = None;
        let mut seams = 0usize;
        for (f, pose) in poses.iter().enumerate() {
            let images = a.render(f);
            let rep = b
                .texture_frame(pose, &images, &labels.labels[f])
                .expect("frame");
            let full = FullPath {
                a: &a,
                cfg: &cfg,
                poisson: &poisson,
                map: &map,
            };
            let (want, raw_jump) = full.frame(pose, &images, &labels.labels[f], &mut colour);
            assert_eq!(b.texture(), &want, "coarsening {coarsening}, frame {f}");
            assert_eq!(rep.seam_jump_raw.to_bits(), raw_jump.to_bits());
            seams += b
                .texel_labels()
                .windows(2)
                .filter(|p| p[0] != p[1] && p[0] != NO_LABEL && p[1] != NO_LABEL)
                .count();
        }
        assert!(seams > 0, "the clip has label seams");
    }
}
