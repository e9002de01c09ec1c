//! Replays the fuzz corpus (`fuzz/corpus/<target>/`: the seeds, and every input the
//! harness once failed on, kept there after its fix) through the fuzz targets.
//! `tools/run fuzz SECONDS` searches for new failures; this holds the found ones.

#[path = "../fuzz/targets.rs"]
mod targets;

#[test]
fn every_corpus_input_passes_its_target() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let scratch = std::env::temp_dir().join(format!("illum-fuzz-corpus-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let mut count = 0;
    for target in targets::TARGETS {
        let mut files: Vec<_> = std::fs::read_dir(root.join(target))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "no seeds for {target}");
        for file in files {
            let input = std::fs::read(&file).unwrap();
            let result = std::panic::catch_unwind(|| targets::run(target, &input, &scratch));
            assert!(result.is_ok(), "{target}: {} fails", file.display());
            count += 1;
        }
    }
    assert!(count >= 12, "{count} corpus inputs");
    std::fs::remove_dir_all(&scratch).unwrap();
}
