//! Alpha-expansion on the shared labelling instances (`shared/peers/mrf`),
//! scored against the best reference energies of the peer solvers (GCO,
//! PyMaxflow): ours must be below them or within 1 %.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use facetex::{ExpansionConfig, Mrf, alpha_expansion};

/// Allowed excess over the reference energy (relative).
const TOLERANCE: f64 = 0.01;

/// The 20k-node instance ships with the crate's tests (1.4 MB), so it always checks.
fn shipped(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The larger instances stay in the peers' folder beside the checkout (`../shared/peers/mrf`);
/// their tests are `#[ignore]`d and fail with a message when asked for without the file.
fn shared(name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/peers/mrf")
        .join(name);
    assert!(
        path.exists(),
        "{} is missing: this test needs the peers' MRF instances beside the checkout \
         (../shared/peers/mrf), as CI has them",
        path.display()
    );
    path
}

fn check(path: &std::path::Path, reference: f64) {
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let file = File::open(path).expect("instance opens");
    let mrf = Mrf::read_text(BufReader::new(file)).expect("instance parses");
    let start = std::time::Instant::now();
    let out = alpha_expansion(&mrf, None, &ExpansionConfig::default()).expect("runs");
    let elapsed = start.elapsed();
    println!(
        "{name}: energy {:.6} (reference {reference:.6}, ratio {:.6}), {} cycles, converged {}, {:.1} ms",
        out.energy,
        out.energy / reference,
        out.cycles,
        out.converged,
        elapsed.as_secs_f64() * 1e3
    );
    assert!(out.converged);
    mrf.check_labels(&out.labels).expect("feasible labelling");
    assert!((out.energy - mrf.energy(&out.labels)).abs() <= 1e-9 * out.energy);
    assert!((out.unary + out.pairwise - out.energy).abs() <= 1e-9 * out.energy);
    assert!(
        out.energy <= reference * (1.0 + TOLERANCE),
        "{name}: energy {} is more than 1 % above {reference}",
        out.energy
    );
    let start_energy = mrf.energy(&mrf.argmin_unary());
    assert!(out.energy < start_energy);
}

#[test]
fn shared_instance_t20000_l4() {
    check(&shipped("mrf_T20000_L4.txt"), 4830.741760);
}

#[test]
#[ignore = "needs ../shared/peers/mrf/mrf_T100000_L8.txt (10 MB, not shipped); .ci/run runs it"]
fn shared_instance_t100000_l8() {
    check(&shared("mrf_T100000_L8.txt"), 11256.751038);
}
