//! A trace written by hymes in trace format 2 (every step with s_t and s_{t+1} inline, both also on
//! `/hymes/memory` at every step) reads back: the same run header as today's, its memories shared
//! where consecutive steps hold equal ones.

use std::sync::Arc;

use hymes_loop::record::Mode;
use hymes_loop::{StageJudge, TraceReader, VlmProtocol};

fn fixture() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/format-2-observe-pick-vlm-none.mcap")
}

#[test]
fn a_format_2_trace_reads_with_its_memories_inline() {
    let trace = TraceReader::open(fixture()).expect("reads");
    let run = &trace.run;
    assert_eq!(run.mode, Mode::Hymes);
    assert_eq!(run.judge, StageJudge::Pace);
    assert_eq!(run.settings.vlm, VlmProtocol::None);
    // written before the detector's bias, correlation and missed or false detections: they read
    // as 0, what it ran
    assert_eq!(
        run.settings.perception,
        hymes_loop::PerceptionConfig::independent_noise(0.005)
    );
    assert_eq!(trace.episodes.len(), 1);
    let episode = &trace.episodes[0];
    assert_eq!(episode.meta.task, "real-observe-pick");
    assert_eq!(episode.meta.seed, 10002);
    let first = episode.meta.initial_memory.as_ref().expect("s_1");
    assert!(!episode.steps.is_empty());
    assert_eq!(episode.steps[0].memory.as_deref(), Some(&**first));
    let mut shared = 0;
    for pair in episode.steps.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        assert!(!a.truth_now.is_empty(), "format 2 records truth_now");
        // s_{t+1} of one step is s_t of the next.
        assert_eq!(a.memory_after, b.memory);
        if let (Some(x), Some(y)) = (&a.memory, &b.memory)
            && Arc::ptr_eq(x, y)
        {
            shared += 1;
        }
    }
    assert!(
        shared > 0,
        "equal memories of consecutive steps are kept once"
    );
    assert!(episode.outcome.is_some());
}
