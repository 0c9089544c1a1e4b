//! Checkpoint folders: manifest last, verification, fallback to the previous one.

use std::collections::BTreeMap;

use uada::pipeline::checkpoint::{self, MANIFEST};

use crate::support::*;

fn files(step: u64) -> Vec<(String, Vec<u8>)> {
    vec![
        ("agent.safetensors".into(), (0..5000u32).map(|i| (i * 7 + step as u32) as u8).collect()),
        ("state.json".into(), format!("{{\"step\": {step}}}").into_bytes()),
    ]
}

fn write(run: &std::path::Path, step: u64, keep: usize) -> std::path::PathBuf {
    let f = files(step);
    let refs: Vec<(&str, &[u8])> = f.iter().map(|(n, b)| (n.as_str(), b.as_slice())).collect();
    checkpoint::write(run, step, &refs, BTreeMap::from([("note".to_string(), "test".to_string())]), keep).unwrap()
}

#[test]
fn the_newest_complete_checkpoint_is_found_and_old_ones_pruned() {
    let run = temp_dir("ckpt_latest");
    assert!(checkpoint::latest(&run).unwrap().is_none());
    for step in [100, 200, 300] {
        write(&run, step, 2);
    }
    let found = checkpoint::latest(&run).unwrap().unwrap();
    assert_eq!(found.manifest.step, 300);
    assert!(found.skipped.is_empty());
    assert_eq!(found.manifest.files.len(), 2);
    assert_eq!(std::fs::read(found.dir.join("state.json")).unwrap(), b"{\"step\": 300}");
    // keep = 2: step 100 is gone
    assert!(!checkpoint::step_dir(&run, 100).exists());
    assert!(checkpoint::step_dir(&run, 200).exists());
    assert!(files_in(&found.dir).iter().all(|f| !f.starts_with('.')), "no temporary files left");
}

#[test]
fn a_corrupt_or_incomplete_checkpoint_is_refused_and_the_previous_used() {
    let run = temp_dir("ckpt_corrupt");
    write(&run, 10, 3);
    let newest = write(&run, 20, 3);
    // flip one byte: the checksum no longer matches
    let path = newest.join("agent.safetensors");
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[1234] ^= 0xFF;
    std::fs::write(&path, &bytes).unwrap();
    let err = checkpoint::verify(&newest).unwrap_err().to_string();
    assert!(err.contains("agent.safetensors") && err.contains("checksum"), "{err}");
    let found = checkpoint::latest(&run).unwrap().unwrap();
    assert_eq!(found.manifest.step, 10, "the previous checkpoint is used");
    assert_eq!(found.skipped.len(), 1);
    assert!(found.skipped[0].contains("agent.safetensors") && found.skipped[0].contains("checksum"), "{:?}", found.skipped);

    // a truncated file is named with both sizes
    std::fs::write(&path, &bytes[..100]).unwrap();
    let err = checkpoint::verify(&newest).unwrap_err().to_string();
    assert!(err.contains("100 bytes") && err.contains("5000"), "{err}");

    // a kill before the manifest: files present, no manifest → incomplete
    let partial = checkpoint::step_dir(&run, 30);
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(partial.join("agent.safetensors"), b"half").unwrap();
    let found = checkpoint::latest(&run).unwrap().unwrap();
    assert_eq!(found.manifest.step, 10);
    assert!(found.skipped.iter().any(|s| s.contains("incomplete")), "{:?}", found.skipped);
}

#[test]
fn a_checkpoint_from_a_newer_schema_is_refused_with_both_versions() {
    let run = temp_dir("ckpt_schema");
    let dir = write(&run, 5, 1);
    let m = std::fs::read_to_string(dir.join(MANIFEST)).unwrap();
    let newer = uada::data::schema::SCHEMA_VERSION + 1;
    let m = m.replace(&format!("\"schema_version\": {}", uada::data::schema::SCHEMA_VERSION), &format!("\"schema_version\": {newer}"));
    std::fs::write(dir.join(MANIFEST), m).unwrap();
    let err = checkpoint::latest(&run).unwrap_err().to_string();
    assert!(err.contains(&format!("version {newer}")) && err.contains(&format!("version {}", uada::data::schema::SCHEMA_VERSION)), "{err}");
}

#[test]
fn the_resume_check_names_the_first_differing_key_and_ignores_run_only_keys() {
    use uada::pipeline::config::PipelineConfig;
    use uada::pipeline::resume::{fingerprint, first_difference};
    let base = "[dataset]\npath = \"a.parquet\"\n[learner]\nsteps = 100\n";
    let parse = |s: &str| PipelineConfig::from_toml(s, std::path::Path::new("p.toml")).unwrap();
    let a = fingerprint(&parse(base), 1, 3, 1, 1000);
    // run-only keys may change: the dataset's path, steps, eval and the run folder
    let b = fingerprint(
        &parse("[dataset]\npath = \"moved/a.parquet\"\n[learner]\nsteps = 500\n[eval]\nevery = 7\n[output]\ndir = \"x\"\ncheckpoint_every = 3\n"),
        1,
        3,
        1,
        1000,
    );
    assert_eq!(first_difference(&a, &b), None);
    let c = fingerprint(&parse(&format!("{base}[store]\naugmented_capacity = 5\n")), 1, 3, 1, 1000);
    assert_eq!(first_difference(&a, &c), Some(("store.augmented_capacity".into(), "null".into(), "5".into())));
    let d = fingerprint(&parse(base), 2, 3, 1, 1000);
    assert_eq!(first_difference(&a, &d).unwrap().0, "seed");
    let e = fingerprint(&parse(base), 1, 4, 1, 1000);
    assert_eq!(first_difference(&a, &e).unwrap().0, "dataset.obs_dim");
}
