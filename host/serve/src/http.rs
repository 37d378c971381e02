//! What arrives before a websocket: the HTTP request head, `GET /healthz`, the api key.

use std::time::Duration;

use subtle::ConstantTimeEq;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

/// The longest request head read (openpi's clients send a few hundred bytes).
const MAX_HEAD: usize = 16 * 1024;

/// What the head asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Head {
    /// A websocket upgrade (any path: openpi's clients connect to `/`).
    Websocket,
    /// `GET /healthz`.
    Health,
    /// Anything else: answered 404 and closed.
    Other { method: String, path: String },
}

/// Peeks at the request head without consuming it (the websocket handshake reads it again).
pub(crate) async fn peek_head(stream: &TcpStream, timeout: Duration) -> Result<Head, String> {
    let mut buf = vec![0u8; MAX_HEAD];
    let read = async {
        let mut seen = 0;
        loop {
            let n = stream.peek(&mut buf).await.map_err(|e| e.to_string())?;
            if n == 0 {
                return Err("the peer closed before sending a request".to_string());
            }
            if let Some(end) = find(&buf[..n], b"\r\n\r\n") {
                return Ok(parse(&buf[..end]));
            }
            if n >= MAX_HEAD {
                return Err(format!("the request head is over {MAX_HEAD} bytes"));
            }
            if n == seen {
                // Nothing new yet: peek returns what is buffered at once.
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            seen = n;
        }
    };
    tokio::time::timeout(timeout, read)
        .await
        .map_err(|_| format!("no request head within {} s", timeout.as_secs_f64()))?
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

fn parse(head: &[u8]) -> Head {
    let text = String::from_utf8_lossy(head);
    let mut lines = text.split("\r\n");
    let mut first = lines.next().unwrap_or_default().split_whitespace();
    let method = first.next().unwrap_or_default().to_string();
    let path = first.next().unwrap_or_default().to_string();
    let upgrade = lines.any(|l| {
        l.split_once(':').is_some_and(|(k, v)| {
            k.trim().eq_ignore_ascii_case("upgrade") && v.trim().eq_ignore_ascii_case("websocket")
        })
    });
    if upgrade {
        Head::Websocket
    } else if method == "GET" && path.split('?').next() == Some("/healthz") {
        Head::Health
    } else {
        Head::Other { method, path }
    }
}

/// Writes a whole HTTP response and closes the write side.
pub(crate) async fn respond(
    stream: &mut TcpStream,
    status: &str,
    content_type: &str,
    body: &str,
) -> std::io::Result<()> {
    let response = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(response.as_bytes()).await?;
    stream.shutdown().await
}

/// Whether an `Authorization` header value carries `key` (`Api-Key <key>`, as openpi-client
/// sends it), compared in constant time.
pub(crate) fn authorized(header: Option<&[u8]>, key: &str) -> bool {
    let expected = format!("Api-Key {key}");
    header.is_some_and(|h| h.ct_eq(expected.as_bytes()).into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heads_are_told_apart() {
        let ws = b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade";
        assert_eq!(parse(ws), Head::Websocket);
        assert_eq!(parse(b"GET /healthz HTTP/1.1\r\nHost: x"), Head::Health);
        assert_eq!(parse(b"GET /healthz?x=1 HTTP/1.1"), Head::Health);
        assert_eq!(
            parse(b"POST /infer HTTP/1.1\r\nHost: x"),
            Head::Other {
                method: "POST".into(),
                path: "/infer".into()
            }
        );
    }

    #[test]
    fn the_api_key_must_match_exactly() {
        assert!(authorized(Some(b"Api-Key s3cret"), "s3cret"));
        assert!(!authorized(Some(b"Api-Key s3cre"), "s3cret"));
        assert!(!authorized(Some(b"Api-Key s3cret "), "s3cret"));
        assert!(!authorized(Some(b"Bearer s3cret"), "s3cret"));
        assert!(!authorized(None, "s3cret"));
    }
}
