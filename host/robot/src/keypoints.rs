//! Where a real arm's camera view comes from: a pluggable [`KeypointSource`].
//!
//! A robot has cameras and, somewhere, a detector that turns their frames into named points.
//! hymes does not run one: a source hands the environment what the cameras show now (the named
//! points in view, and a card's text), and the loop's perception tracks them (seen-once,
//! last-seen) as it does the arena's. [`NoKeypoints`] shows nothing; [`SocketKeypoints`] reads a
//! user's detector from a local Unix socket, one JSON line per camera frame:
//!
//! ```json
//! {"keypoints": [{"name": "button", "position_m": [0.22, -0.05, 0.03]}], "text": null}
//! ```
//!
//! Each line replaces the view before it; `text` (optional) is what a card in view reads. A view
//! older than the source's `stale_after` counts as nothing in view (a detector that stopped is
//! not a scene that froze). A line that is not such JSON is dropped, and counted.

use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixListener;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hymes_env::{CameraView, Sighting};
use serde::Deserialize;

/// What the cameras show now, from wherever a robot's detector runs.
pub trait KeypointSource: Send + Sync {
    /// The named points in view now, and a card's text.
    fn view(&self) -> CameraView;
    /// What the source is (for reports).
    fn describe(&self) -> String;
}

/// No cameras: nothing is ever in view.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoKeypoints;

impl KeypointSource for NoKeypoints {
    fn view(&self) -> CameraView {
        CameraView::default()
    }
    fn describe(&self) -> String {
        "none".into()
    }
}

#[derive(Debug, Deserialize)]
struct Line {
    keypoints: Vec<Point>,
    #[serde(default)]
    text: Option<String>,
}

#[derive(Debug, Deserialize)]
struct Point {
    name: String,
    position_m: [f64; 3],
    /// The detector's confidence (0..1), optional.
    #[serde(default)]
    confidence: Option<f32>,
}

/// The line format's parse, checked: names non-empty, positions finite.
pub fn parse_line(line: &str) -> Result<CameraView, String> {
    let parsed: Line = serde_json::from_str(line).map_err(|e| e.to_string())?;
    let mut in_view = Vec::with_capacity(parsed.keypoints.len());
    for p in parsed.keypoints {
        if p.name.trim().is_empty() {
            return Err("a keypoint without a name".into());
        }
        if !p.position_m.iter().all(|v| v.is_finite()) {
            return Err(format!(
                "keypoint {:?}: a position that is not finite",
                p.name
            ));
        }
        if let Some(c) = p.confidence
            && !(c.is_finite() && (0.0..=1.0).contains(&c))
        {
            return Err(format!(
                "keypoint {:?}: confidence {c} is not in 0..1",
                p.name
            ));
        }
        in_view.push(Sighting {
            name: p.name,
            position_m: p.position_m,
            confidence: p.confidence,
        });
    }
    Ok(CameraView {
        in_view,
        text: parsed.text,
    })
}

#[derive(Debug, Default)]
struct Latest {
    view: Option<(Instant, CameraView)>,
    dropped: u64,
}

/// Keypoints a detector writes to a Unix socket hymes listens on (see the module docs).
#[derive(Debug)]
pub struct SocketKeypoints {
    path: PathBuf,
    latest: Arc<Mutex<Latest>>,
    stale_after: Duration,
}

impl SocketKeypoints {
    /// Listens on `path` (a stale socket file there is replaced); each connection's lines are
    /// read on a thread of its own.
    pub fn listen(path: &Path, stale_after: Duration) -> std::io::Result<SocketKeypoints> {
        if path.exists() {
            std::fs::remove_file(path)?;
        }
        let listener = UnixListener::bind(path)?;
        let latest = Arc::new(Mutex::new(Latest::default()));
        let shared = Arc::clone(&latest);
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let shared = Arc::clone(&shared);
                std::thread::spawn(move || {
                    for line in BufReader::new(stream).lines() {
                        let Ok(line) = line else { break };
                        if line.trim().is_empty() {
                            continue;
                        }
                        let mut latest = shared.lock().unwrap_or_else(|p| p.into_inner());
                        match parse_line(&line) {
                            Ok(view) => latest.view = Some((Instant::now(), view)),
                            Err(_) => latest.dropped += 1,
                        }
                    }
                });
            }
        });
        Ok(SocketKeypoints {
            path: path.to_path_buf(),
            latest,
            stale_after,
        })
    }

    /// Lines that were not the format, so far.
    pub fn dropped(&self) -> u64 {
        self.latest
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .dropped
    }
}

impl KeypointSource for SocketKeypoints {
    fn view(&self) -> CameraView {
        let latest = self.latest.lock().unwrap_or_else(|p| p.into_inner());
        match &latest.view {
            Some((at, view)) if at.elapsed() <= self.stale_after => view.clone(),
            _ => CameraView::default(),
        }
    }
    fn describe(&self) -> String {
        format!("socket {}", self.path.display())
    }
}

impl Drop for SocketKeypoints {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;
    use std::os::unix::net::UnixStream;

    use super::*;

    #[test]
    fn lines_parse_and_bad_ones_are_refused_by_reason() {
        let v = parse_line(
            r#"{"keypoints": [{"name": "button", "position_m": [0.2, 0.0, 0.03]}], "text": "3"}"#,
        )
        .unwrap();
        assert_eq!(v.in_view[0].name, "button");
        assert_eq!(v.text.as_deref(), Some("3"));
        assert!(
            parse_line(r#"{"keypoints": []}"#)
                .unwrap()
                .in_view
                .is_empty()
        );
        assert!(parse_line("nope").is_err());
        assert!(parse_line(r#"{"keypoints": [{"name": "", "position_m": [0, 0, 0]}]}"#).is_err());
        assert!(parse_line(r#"{"keypoints": [{"name": "a", "position_m": [0, 0]}]}"#).is_err());
        let sure = parse_line(
            r#"{"keypoints": [{"name": "a", "position_m": [0, 0, 0], "confidence": 0.4}]}"#,
        )
        .unwrap();
        assert_eq!(sure.in_view[0].confidence, Some(0.4));
        assert_eq!(v.in_view[0].confidence, None);
        let e = parse_line(
            r#"{"keypoints": [{"name": "a", "position_m": [0, 0, 0], "confidence": 1.5}]}"#,
        )
        .unwrap_err();
        assert!(e.contains("confidence 1.5 is not in 0..1"), "{e}");
    }

    #[test]
    fn a_detector_on_the_socket_is_seen_and_goes_stale() {
        let dir = std::env::temp_dir().join(format!("hymes-kp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("kp.sock");
        let source = SocketKeypoints::listen(&path, Duration::from_millis(300)).unwrap();
        assert!(source.view().in_view.is_empty());
        let mut detector = UnixStream::connect(&path).unwrap();
        writeln!(detector, "garbage").unwrap();
        writeln!(
            detector,
            r#"{{"keypoints": [{{"name": "button", "position_m": [0.2, -0.05, 0.03]}}]}}"#
        )
        .unwrap();
        detector.flush().unwrap();
        let started = Instant::now();
        while source.view().in_view.is_empty() && started.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(source.view().in_view[0].position_m, [0.2, -0.05, 0.03]);
        assert_eq!(source.dropped(), 1);
        std::thread::sleep(Duration::from_millis(400));
        assert!(
            source.view().in_view.is_empty(),
            "a stale view shows nothing"
        );
        drop(source);
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
