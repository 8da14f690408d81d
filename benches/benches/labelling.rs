//! Alpha-expansion (`facetex::alpha_expansion`, paper eq. 15) on the shared
//! labelling instances `shared/peers/mrf/mrf_T{T}_L{L}.txt`, one
//! `BenchmarkId` per instance; throughput in MRF nodes.
//!
//! Peer figures on the same 2-core machine (`shared/peers/labelling.py`):
//! GCO expansion took 16 ms (T20000_L4) and 237 ms (T100000_L8). Target: no
//! slower. An instance whose file is missing is skipped with a note.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use facetex::{ExpansionConfig, Mrf, alpha_expansion};

/// The shared instances, by file stem.
const INSTANCES: [&str; 2] = ["mrf_T20000_L4", "mrf_T100000_L8"];

fn load(name: &str) -> Option<Mrf> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/peers/mrf")
        .join(format!("{name}.txt"));
    let Ok(file) = File::open(&path) else {
        eprintln!("skipping {name}: {} is missing", path.display());
        return None;
    };
    match Mrf::read_text(BufReader::new(file)) {
        Ok(mrf) => Some(mrf),
        Err(e) => {
            eprintln!("skipping {name}: {e}");
            None
        }
    }
}

fn labelling(c: &mut Criterion) {
    let mut group = c.benchmark_group("alpha_expansion");
    group.sample_size(20);
    let cfg = ExpansionConfig::default();
    for name in INSTANCES {
        let Some(mrf) = load(name) else {
            continue;
        };
        group.throughput(Throughput::Elements(mrf.num_nodes() as u64));
        group.bench_with_input(BenchmarkId::from_parameter(name), &mrf, |b, mrf| {
            b.iter(|| alpha_expansion(mrf, None, &cfg).map(|l| l.energy))
        });
        if let Ok(out) = alpha_expansion(&mrf, None, &cfg) {
            eprintln!(
                "{name}: energy {:.6}, {} cycles, converged {}",
                out.energy, out.cycles, out.converged
            );
        }
    }
    group.finish();
}

criterion_group!(benches, labelling);
criterion_main!(benches);
