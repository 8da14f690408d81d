//! A short fuzz campaign per parser, as CI runs it: no input may make a parser panic.

use tools::fuzz::{Target, fuzz, seeds};

/// Cases per parser in CI (long campaigns: the `fuzz` example).
const CASES: u64 = 3_000;

#[test]
fn every_seed_input_is_accepted() {
    for t in Target::ALL {
        let s = seeds(t);
        assert!(!s.is_empty(), "{}: no seed inputs", t.name());
        for (i, input) in s.iter().enumerate() {
            assert!(t.run(input), "{}: seed {i} is refused", t.name());
        }
    }
}

#[test]
fn no_parser_panics_on_mutated_inputs() {
    for t in Target::ALL {
        let s = fuzz(t, CASES, 2026);
        assert_eq!(s.cases, CASES);
        assert_eq!(
            s.panics,
            0,
            "{}: {} panics, first: {:?}",
            t.name(),
            s.panics,
            s.first_panic
                .as_ref()
                .map(|(input, msg)| (String::from_utf8_lossy(input).into_owned(), msg))
        );
        // The mutations reach both outcomes: some inputs stay valid, most are refused.
        assert!(s.refused > 0, "{}: no mutated input was refused", t.name());
        assert!(
            s.accepted > 0,
            "{}: no mutated input was accepted",
            t.name()
        );
    }
}
