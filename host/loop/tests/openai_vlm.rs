//! The OpenAI-compatible VLM client against a local HTTP test server on 127.0.0.1: a good answer,
//! garbage, a server error then success (retry), a slow server (timeout), nobody listening, and a
//! full queue. Every server here answers a bounded number of requests and stops by itself.

#![allow(clippy::unwrap_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use hymes_loop::{OpenAiConfig, OpenAiVlm, Vlm, VlmAnswer, VlmBackend, VlmEnv, VlmQuery};

/// One canned reply: (status, body, delay before replying).
type Reply = (u16, String, Duration);

/// Serve `replies` in order, one connection each; returns the base URL and the requests seen
/// (head lines, body).
fn serve(replies: Vec<Reply>) -> (String, mpsc::Receiver<(String, String)>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://{}/v1", listener.local_addr().unwrap());
    let (seen, requests) = mpsc::channel();
    thread::spawn(move || {
        for (status, body, delay) in replies {
            let Ok((stream, _)) = listener.accept() else {
                return;
            };
            stream
                .set_read_timeout(Some(Duration::from_secs(5)))
                .unwrap();
            let mut reader = BufReader::new(stream);
            let mut length = 0;
            let mut head = String::new();
            loop {
                let mut line = String::new();
                if reader.read_line(&mut line).unwrap_or(0) == 0 || line == "\r\n" {
                    break;
                }
                head.push_str(&line);
                if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                    length = v.trim().parse().unwrap_or(0);
                }
            }
            let mut request = vec![0; length];
            if reader.read_exact(&mut request).is_err() {
                continue;
            }
            let _ = seen.send((head, String::from_utf8_lossy(&request).into_owned()));
            thread::sleep(delay);
            let mut stream = reader.into_inner();
            let head = format!(
                "HTTP/1.1 {status} X\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n",
                body.len()
            );
            let _ = stream.write_all(head.as_bytes());
            let _ = stream.write_all(body.as_bytes());
        }
    });
    (url, requests)
}

fn chat(content: &str) -> String {
    serde_json::json!({"choices": [{"message": {"role": "assistant", "content": content}}]})
        .to_string()
}

fn config(url: &str) -> OpenAiConfig {
    OpenAiConfig {
        base_url: url.into(),
        timeout: Duration::from_millis(500),
        retries: 1,
        ..OpenAiConfig::default()
    }
}

fn query(step: u32) -> VlmQuery {
    VlmQuery {
        step,
        asked_at: step * 4,
        stage: 2,
        question: "Is the butter on plate 2?".into(),
        frames: vec![vec![0x89, b'P', b'N', b'G'], vec![1, 2, 3]],
        truth: hymes_env::VlmTruth::Unknown,
    }
}

/// Poll until an answer arrives (bounded).
fn wait(vlm: &mut dyn Vlm) -> VlmAnswer {
    let started = Instant::now();
    loop {
        if let Some(a) = vlm.poll(99).pop() {
            return a;
        }
        assert!(started.elapsed() < Duration::from_secs(20), "no answer");
        thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_good_answer_arrives_and_the_request_is_well_formed() {
    // The server takes a second to answer; `ask` returns long before.
    let delay = Duration::from_millis(1000);
    let (url, requests) = serve(vec![(
        200,
        chat(r#"{"done": true, "confidence": 0.8}"#),
        delay,
    )]);
    let mut vlm = OpenAiVlm::new(OpenAiConfig {
        timeout: Duration::from_secs(5),
        ..config(&url)
    });
    let started = Instant::now();
    vlm.ask(query(7));
    assert!(started.elapsed() < delay / 2, "ask must not block");
    assert!(
        vlm.poll(8).is_empty(),
        "no answer before the server gives one"
    );
    let a = wait(&mut vlm);
    assert_eq!((a.asked_step, a.stage, a.done), (7, 2, Some(true)));
    assert_eq!(
        a.asked_at, 28,
        "the environment step travels with the answer"
    );
    let body: serde_json::Value = serde_json::from_str(&requests.recv().unwrap().1).unwrap();
    assert_eq!(body["temperature"], 0);
    assert_eq!(body["response_format"]["type"], "json_schema");
    let parts = body["messages"][1]["content"].as_array().unwrap();
    assert_eq!(parts[0]["text"], "Is the butter on plate 2?");
    assert_eq!(parts.len(), 3);
    assert!(
        parts[1]["image_url"]["url"]
            .as_str()
            .unwrap()
            .starts_with("data:image/png;base64,iVBORw")
    );
}

#[test]
fn garbage_is_no_answer_with_its_reason() {
    let (url, _) = serve(vec![
        (200, "this is not json".into(), Duration::ZERO),
        (200, chat("the butter looks lovely"), Duration::ZERO),
    ]);
    let mut vlm = OpenAiVlm::new(config(&url));
    vlm.ask(query(1));
    let a = wait(&mut vlm);
    assert_eq!(a.done, None);
    assert!(a.note.contains("garbage (not JSON)"), "{}", a.note);
    vlm.ask(query(2));
    let a = wait(&mut vlm);
    assert_eq!(a.done, None);
    assert!(a.note.contains("no boolean `done`"), "{}", a.note);
}

#[test]
fn a_server_error_is_retried() {
    let (url, _) = serve(vec![
        (503, "busy".into(), Duration::ZERO),
        (200, chat("no"), Duration::ZERO),
    ]);
    let mut vlm = OpenAiVlm::new(config(&url));
    vlm.ask(query(1));
    assert_eq!(wait(&mut vlm).done, Some(false));
}

#[test]
fn a_slow_server_times_out_and_a_client_error_is_not_retried() {
    let slow = Duration::from_millis(1500);
    let (url, _) = serve(vec![(200, chat("yes"), slow), (200, chat("yes"), slow)]);
    let mut vlm = OpenAiVlm::new(config(&url));
    vlm.ask(query(1));
    let a = wait(&mut vlm);
    assert_eq!(a.done, None);
    assert!(a.note.contains("after 2 attempts"), "{}", a.note);

    let (url, _) = serve(vec![(
        400,
        r#"{"error": "bad model"}"#.into(),
        Duration::ZERO,
    )]);
    let mut vlm = OpenAiVlm::new(config(&url));
    vlm.ask(query(1));
    let a = wait(&mut vlm);
    assert!(a.note.contains("refused the query (400)"), "{}", a.note);
}

#[test]
fn nobody_listening_is_no_answer() {
    let port = TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut vlm = OpenAiVlm::new(config(&format!("http://127.0.0.1:{port}/v1")));
    vlm.ask(query(1));
    let a = wait(&mut vlm);
    assert_eq!(a.done, None);
    assert!(a.note.contains("unreachable"), "{}", a.note);
}

#[test]
fn a_full_queue_drops_the_query_at_once() {
    let slow = Duration::from_millis(800);
    let (url, _) = serve(vec![(200, chat("yes"), slow); 2]);
    let mut vlm = OpenAiVlm::new(OpenAiConfig {
        max_pending: 1,
        retries: 0,
        timeout: Duration::from_secs(5),
        ..config(&url)
    });
    for step in 0..4 {
        vlm.ask(query(step));
    }
    let now = vlm.poll(5);
    assert!(!now.is_empty(), "at least one query was dropped at once");
    assert!(
        now.iter()
            .all(|a| a.done.is_none() && a.note.starts_with("VLM busy")),
        "{now:?}"
    );
}

#[test]
fn a_backend_parsed_from_openai_url_reaches_the_server_with_the_key_and_model() {
    let (url, requests) = serve(vec![(
        200,
        chat(r#"{"done": false, "confidence": 0.35}"#),
        Duration::ZERO,
    )]);
    let env = VlmEnv {
        model: Some("test-model".into()),
        api_key: Some("sekret-key".into()),
        ca_file: None,
    };
    let backend = VlmBackend::parse(&format!("openai:{url}"), &env).unwrap();
    assert_eq!(backend.to_string(), format!("openai:{url}"));
    let mut vlm = backend.start(0).unwrap();
    vlm.ask(query(4));
    let a = wait(vlm.as_mut());
    assert_eq!((a.asked_step, a.done), (4, Some(false)));
    assert!((a.confidence - 0.35).abs() < 1e-6, "{}", a.confidence);
    let (head, body) = requests.recv().unwrap();
    let head = head.to_ascii_lowercase();
    assert!(head.starts_with("post /v1/chat/completions "), "{head}");
    assert!(
        head.lines()
            .any(|l| l.trim_end() == "authorization: bearer sekret-key"),
        "{head}"
    );
    let body: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(body["model"], "test-model");
    // Without a key, no authorization header.
    let (url, requests) = serve(vec![(200, chat("yes"), Duration::ZERO)]);
    let backend = VlmBackend::parse(&format!("openai:{url}"), &VlmEnv::default()).unwrap();
    let mut vlm = backend.start(0).unwrap();
    vlm.ask(query(1));
    assert_eq!(wait(vlm.as_mut()).done, Some(true));
    let (head, _) = requests.recv().unwrap();
    assert!(
        !head.to_ascii_lowercase().contains("authorization:"),
        "{head}"
    );
}

/// One HTTPS request answered with `body` by a TLS server with the test CA's certificate; the
/// request's head and body, or why the handshake failed.
/// A request's head and body, or why the TLS handshake failed.
type Seen = Result<(String, String), String>;

fn serve_tls(body: String) -> (String, mpsc::Receiver<Seen>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("https://{}/v1", listener.local_addr().unwrap());
    let (seen, requests) = mpsc::channel();
    thread::spawn(move || {
        let Ok((stream, _)) = listener.accept() else {
            return;
        };
        stream
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut reader = BufReader::new(hymes_tests::tls::accept(stream));
        let mut head = String::new();
        let mut length = 0;
        loop {
            let mut line = String::new();
            match reader.read_line(&mut line) {
                Ok(0) => break,
                Ok(_) if line == "\r\n" => break,
                Ok(_) => {}
                Err(e) => {
                    let _ = seen.send(Err(e.to_string()));
                    return;
                }
            }
            if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
                length = v.trim().parse().unwrap_or(0);
            }
            head.push_str(&line);
        }
        let mut request = vec![0; length];
        let _ = reader.read_exact(&mut request);
        let _ = seen.send(Ok((head, String::from_utf8_lossy(&request).into_owned())));
        let mut stream = reader.into_inner();
        let reply = format!(
            "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\ncontent-length: {}\r\nconnection: close\r\n\r\n{body}",
            body.len()
        );
        let _ = stream.write_all(reply.as_bytes());
        let _ = stream.flush();
        stream.conn.send_close_notify();
        let _ = stream.flush();
    });
    (url, requests)
}

#[test]
fn an_https_server_is_asked_over_tls_trusting_the_ca_it_names() {
    let (url, requests) = serve_tls(chat(r#"{"done": true, "confidence": 0.8}"#));
    let env = VlmEnv {
        model: Some("m".into()),
        api_key: Some("sekret-key".into()),
        ca_file: Some(hymes_tests::tls::ca_file()),
    };
    let mut vlm = VlmBackend::parse(&format!("openai:{url}"), &env)
        .unwrap()
        .start(0)
        .unwrap();
    vlm.ask(query(2));
    let a = wait(vlm.as_mut());
    assert_eq!(a.done, Some(true), "{}", a.note);
    let (head, _) = requests.recv().unwrap().expect("a request over TLS");
    assert!(
        head.to_ascii_lowercase()
            .contains("authorization: bearer sekret-key"),
        "{head}"
    );
}

#[test]
fn an_https_server_whose_certificate_is_not_trusted_gets_no_request() {
    let (url, requests) = serve_tls(chat(r#"{"done": true, "confidence": 0.8}"#));
    // Mozilla's roots: the test CA is not among them.
    let env = VlmEnv {
        api_key: Some("sekret-key".into()),
        ..VlmEnv::default()
    };
    let mut vlm = VlmBackend::parse(&format!("openai:{url}"), &env)
        .unwrap()
        .start(0)
        .unwrap();
    vlm.ask(query(2));
    let a = wait(vlm.as_mut());
    assert_eq!(a.done, None);
    assert!(
        a.note.to_ascii_lowercase().contains("certificate")
            || a.note.to_ascii_lowercase().contains("issuer"),
        "{}",
        a.note
    );
    // The server saw the handshake fail, never a request.
    assert!(
        requests
            .recv_timeout(Duration::from_secs(5))
            .is_ok_and(|r| r.is_err()),
        "no request reached the server"
    );
}
