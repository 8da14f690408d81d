//! Alpha-expansion on the shared labelling instances (`shared/peers/mrf`),
//! scored against the best reference energies of the peer solvers (GCO,
//! PyMaxflow): ours must be below them or within 1 %.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use facetex::{ExpansionConfig, Mrf, alpha_expansion};

/// Allowed excess over the reference energy (relative).
const TOLERANCE: f64 = 0.01;

/// The instance file, found from the workspace root (`../shared/peers/mrf`).
fn instance(name: &str) -> Option<PathBuf> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/peers/mrf")
        .join(name);
    if path.exists() {
        Some(path)
    } else {
        println!("skipping: {} is missing", path.display());
        None
    }
}

fn check(name: &str, reference: f64) {
    let Some(path) = instance(name) else {
        return;
    };
    let file = File::open(&path).expect("instance opens");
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
    check("mrf_T20000_L4.txt", 4830.741760);
}

#[test]
fn shared_instance_t100000_l8() {
    check("mrf_T100000_L8.txt", 11256.751038);
}
