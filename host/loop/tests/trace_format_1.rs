//! A trace written by hymes before trace format 2 reads back: its run header's settings carried
//! over into today's layout, its steps without the fields format 2 added.

use hymes_loop::record::Mode;
use hymes_loop::{StageJudge, TraceReader, VlmProtocol};

fn fixture() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/format-1-observe-pick-vlm-none.mcap")
}

#[test]
fn a_format_1_trace_reads_with_its_settings_carried_over() {
    let trace = TraceReader::open(fixture()).expect("reads");
    let run = &trace.run;
    assert_eq!(run.mode, Mode::Hymes);
    assert_eq!(run.judge, StageJudge::Pace, "format 1 knew only PACE");
    // `--vlm none`: format 1 wrote NaN numbers (`null`), not which backend ran
    assert_eq!(run.settings.vlm, VlmProtocol::NotRecorded);
    // the detector then: a fresh independent draw a step, no bias, no missed or false detections
    assert_eq!(
        run.settings.perception,
        hymes_loop::PerceptionConfig::independent_noise(0.005)
    );
    assert_eq!(run.settings.pace.sources.to_string(), "all");
    assert_eq!(run.settings.guidance, [700.0, 15.0, 0.4]);
    assert_eq!(
        run.program.as_ref().map(|p| p.name.as_str()),
        Some("hymes_plugin_observe_pick.wasm")
    );
    assert_eq!(trace.episodes.len(), 1);
    let episode = &trace.episodes[0];
    assert_eq!(episode.meta.task, "real-observe-pick");
    assert_eq!(episode.meta.seed, 10002);
    assert!(!episode.steps.is_empty());
    for step in &episode.steps {
        assert!(step.truth_now.is_empty() && step.oracle.is_none());
        assert!(!step.truth.is_empty());
    }
    let outcome = episode.outcome.as_ref().expect("finished");
    assert_eq!(outcome.tsr, 1.0);
}
