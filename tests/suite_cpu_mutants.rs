//! The conformance suite must fail each deliberate fault of the fast CPU backend and
//! the shared packing (`illum::mutants`), as it fails the shader's mutants
//! (`suite.rs`). One test, so that no other test of this process runs while a mutant
//! is on.

use illum::mutants::{self, Mutant};
use illum::suite::{self, Status};
use illum::FastCpu;

#[test]
fn every_cpu_and_packing_mutant_fails_the_conformance_suite() {
    let cases = suite::cases();
    mutants::set(None);
    let clean = suite::run_cases(&FastCpu, "", &cases, None);
    assert!(clean.iter().all(|r| r.status == Status::Pass));
    let mut survivors = Vec::new();
    for mutant in Mutant::ALL {
        mutants::set(Some(mutant));
        let results = suite::run_cases(&FastCpu, "", &cases, None);
        mutants::set(None);
        let failed: Vec<&str> = results
            .iter()
            .filter(|r| r.status == Status::Fail && !r.note.starts_with("error"))
            .map(|r| r.name.as_str())
            .collect();
        eprintln!(
            "{mutant:?}: {} of {} cases fail",
            failed.len(),
            results.len()
        );
        if failed.is_empty() {
            survivors.push(mutant);
        }
    }
    assert!(
        survivors.is_empty(),
        "mutants the suite passes: {survivors:?}"
    );
}
