//! What the tracker is handed in a real capture: a rough proxy head and fiducials clicked by
//! hand, instead of the very mesh the frames are rendered from and exact projections.
//!
//! [`SyntheticActor::proxy`] decimates the head ([`crate::decimate`](mod@crate::decimate)) with the landmark
//! vertices locked; [`SyntheticActor::clicked_keyframe`] adds seeded Gaussian noise to the
//! landmarks' projections; [`SyntheticActor::dataset_head`] is what
//! [`SyntheticActor::write_dataset`] writes, as [`super::SyntheticConfig::proxy_triangles`] and
//! [`super::SyntheticConfig::fiducial_noise_px`] say. The proxy keeps the true head's model
//! coordinates (a kept vertex does not move), so poses of the one are poses of the other and
//! tracking on the proxy can be scored on the true head's vertices.

use super::SyntheticActor;
use super::noise::{STREAM_FIDUCIALS, SplitMix64, derive_seed};
use crate::dataset::Keyframe;
use crate::decimate::{DecimateConfig, Decimation, decimate};
use crate::error::Result;
use crate::mesh::TriMesh;

/// The head and keyframe a dataset of the actor hands the tracker ([`SyntheticActor::dataset_head`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetHead {
    /// The mesh written as `mesh.obj` / `jaw.obj`: the proxy, or the rendered head.
    pub mesh: TriMesh,
    /// The keyframe written as `fiducials.json`, vertices numbered in `mesh`.
    pub keyframe: Keyframe,
    /// The decimation, when `mesh` is a proxy.
    pub proxy: Option<Decimation>,
}

/// Adds Gaussian noise of `sigma_px` pixels (per axis) to every point of `keyframe`, from the
/// generator seeded by `seed`: the same seed and keyframe give the same points.
pub fn perturb_keyframe(keyframe: &mut Keyframe, sigma_px: f64, seed: u64) {
    if sigma_px == 0.0 {
        return;
    }
    let mut rng = SplitMix64::new(seed);
    for p in &mut keyframe.points {
        for c in &mut p.uv {
            *c += sigma_px * rng.normal();
        }
    }
}

impl SyntheticActor {
    /// The head decimated to about `triangles` triangles, every landmark vertex kept (see
    /// [`crate::decimate`](mod@crate::decimate)).
    ///
    /// # Errors
    /// [`crate::CoreError::InvalidParameter`] for 0 triangles.
    pub fn proxy(&self, triangles: usize) -> Result<Decimation> {
        let locked = self.landmarks.iter().map(|l| l.vertex).collect();
        decimate(
            &self.mesh,
            &DecimateConfig::new(triangles).with_locked(locked),
        )
    }

    /// The visible landmarks at `frame` as a person would click them: [`SyntheticActor::keyframe`]
    /// with Gaussian noise of [`super::SyntheticConfig::fiducial_noise_px`] on every pixel
    /// position, seeded by the actor's seed and the frame.
    #[must_use]
    pub fn clicked_keyframe(&self, frame: usize) -> Keyframe {
        let mut k = self.keyframe(frame);
        let seed = derive_seed(self.config.seed, STREAM_FIDUCIALS ^ ((frame as u64) << 8));
        perturb_keyframe(&mut k, self.config.fiducial_noise_px, seed);
        k
    }

    /// The mesh and keyframe of `frame` that a dataset of this actor hands the tracker: the
    /// proxy of [`super::SyntheticConfig::proxy_triangles`] (or the rendered head) with the
    /// [`SyntheticActor::clicked_keyframe`] renumbered to its vertices.
    ///
    /// # Errors
    /// Those of [`SyntheticActor::proxy`].
    pub fn dataset_head(&self, frame: usize) -> Result<DatasetHead> {
        let keyframe = self.clicked_keyframe(frame);
        match self.config.proxy_triangles {
            None => Ok(DatasetHead {
                mesh: self.mesh.clone(),
                keyframe,
                proxy: None,
            }),
            Some(n) => {
                let d = self.proxy(n)?;
                let keyframe = d
                    .remap_keyframes(std::slice::from_ref(&keyframe))?
                    .pop()
                    .unwrap_or(keyframe);
                Ok(DatasetHead {
                    mesh: d.mesh.clone(),
                    keyframe,
                    proxy: Some(d),
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Dataset;
    use crate::synthetic::SyntheticConfig;

    type TestResult = std::result::Result<(), Box<dyn std::error::Error>>;

    fn config() -> SyntheticConfig {
        SyntheticConfig {
            image_width: 96,
            image_height: 64,
            texture_size: 64,
            triangles: 2_000,
            ..SyntheticConfig::small()
        }
        .with_total_frames(6)
    }

    /// A proxy dataset holds the decimated head as `mesh.obj` and the rendered one in `truth/`;
    /// its fiducials name proxy vertices at the landmarks' true positions, and the frames are
    /// those of the full head.
    #[test]
    fn a_proxy_dataset_keeps_the_true_head_for_scoring() -> TestResult {
        let plain = SyntheticActor::new(config())?;
        let actor = SyntheticActor::new(SyntheticConfig {
            proxy_triangles: Some(300),
            ..config()
        })?;
        let tmp = tempfile::tempdir()?;
        actor.write_dataset(tmp.path(), 64, |_, _| {})?;
        let ds = Dataset::open(tmp.path())?;
        let n = ds.mesh.num_triangles();
        assert!((299..=300).contains(&n), "{n} triangles");
        assert_eq!(ds.mesh.blendshapes.len(), 1);
        let truth = ds.truth_mesh()?.ok_or("no truth/mesh.obj")?;
        assert_eq!(truth.num_vertices(), actor.mesh.num_vertices());
        assert_eq!(truth.triangles, actor.mesh.triangles);
        let exact = plain.keyframe(0);
        assert_eq!(ds.keyframes[0].points.len(), exact.points.len());
        for (p, e) in ds.keyframes[0].points.iter().zip(&exact.points) {
            let off = (p.uv[0] - e.uv[0]).hypot(p.uv[1] - e.uv[1]);
            assert!(off < 1e-9, "no noise asked for, {off} px off");
            let moved = (ds.mesh.positions[p.vertex] - actor.mesh.positions[e.vertex]).norm();
            assert!(
                moved < 1e-6,
                "fiducial vertex {} moved by {moved}",
                e.vertex
            );
        }
        assert_eq!(ds.read_frame(3)?, {
            let tmp2 = tempfile::tempdir()?;
            plain.write_dataset(tmp2.path(), 64, |_, _| {})?;
            assert!(Dataset::open(tmp2.path())?.truth_mesh()?.is_none());
            Dataset::open(tmp2.path())?.read_frame(3)?
        });
        Ok(())
    }

    /// Clicked fiducials scatter about the true projections with the asked standard deviation
    /// (within the sampling error of some 50 points) and are reproducible.
    #[test]
    fn clicked_fiducials_have_the_asked_noise() -> TestResult {
        let sigma = 2.0;
        let actor = SyntheticActor::new(SyntheticConfig {
            fiducial_noise_px: sigma,
            ..config()
        })?;
        let exact = actor.keyframe(0);
        let clicked = actor.clicked_keyframe(0);
        assert_eq!(clicked, actor.clicked_keyframe(0));
        let d: Vec<f64> = clicked
            .points
            .iter()
            .zip(&exact.points)
            .flat_map(|(c, e)| [c.uv[0] - e.uv[0], c.uv[1] - e.uv[1]])
            .collect();
        assert!(d.len() >= 40, "{} coordinates", d.len());
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        // The rms of n normal samples has a relative standard error of about 1/sqrt(2n).
        let tol = 3.0 / (2.0 * d.len() as f64).sqrt();
        assert!((rms / sigma - 1.0).abs() < tol, "rms {rms} for σ {sigma}");
        Ok(())
    }

    /// Bad proxy and noise settings are refused by the configuration.
    #[test]
    fn bad_settings_are_refused() {
        for c in [
            SyntheticConfig {
                proxy_triangles: Some(10),
                ..config()
            },
            SyntheticConfig {
                fiducial_noise_px: -1.0,
                ..config()
            },
            SyntheticConfig {
                fiducial_noise_px: f64::NAN,
                ..config()
            },
        ] {
            assert!(SyntheticActor::new(c).is_err());
        }
    }
}
