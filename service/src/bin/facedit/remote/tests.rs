//! Tests of the remote backend against a scripted HTTP/1.1 server on a loopback port.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::sync::mpsc;
use std::thread;

use super::*;

/// Serves `answers` in order (status, extra header lines, body), one per connection, and sends
/// each request's first line and body back on the channel.
fn scripted(answers: Vec<(u16, &'static str, &'static str)>) -> (String, mpsc::Receiver<(String, String)>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        for (status, headers, body) in answers {
            let Ok((stream, _)) = listener.accept() else { return };
            let mut reader = BufReader::new(stream);
            let (line, sent) = read_request(&mut reader);
            let _ = tx.send((line, sent));
            let reply = format!(
                "HTTP/1.1 {status} X\r\ncontent-length: {}\r\nconnection: close\r\n{headers}\r\n{body}",
                body.len()
            );
            let _ = reader.get_mut().write_all(reply.as_bytes());
        }
    });
    (base, rx)
}

/// A request's first line and its body.
fn read_request(reader: &mut BufReader<std::net::TcpStream>) -> (String, String) {
    let (first, length) = read_head(reader);
    let mut body = vec![0; length];
    reader.read_exact(&mut body).unwrap();
    (first, String::from_utf8_lossy(&body).into_owned())
}

fn quick() -> RetryPolicy {
    RetryPolicy { max_retries: 3, base: Duration::from_millis(1), cap: Duration::from_millis(5) }
}

fn job(format: TakeFormat, out_format: TakeFormat) -> Job {
    Job { input: "t".into(), output: "o".into(), rel: "t".into(), format, out_format, bytes: 1 }
}

/// A two-frame Live Link Face take.
const TAKE: &str = "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,0.1\n00:00:00:01.000,1,0.2\n";

#[test]
fn retries_503_then_succeeds_and_sends_csv_with_strength() {
    let (base, rx) = scripted(vec![(503, "retry-after: 0\r\n", "{}"), (200, "x-facedit-bundle-sha256: ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12ab12\r\n", TAKE)]);
    let remote = Remote::new(&base, Some("k".into()), quick(), Duration::from_secs(5)).unwrap();
    let out = remote
        .process(&Operation::Clean { strength: 0.5 }, &job(TakeFormat::Csv, TakeFormat::Csv), TAKE.as_bytes(), &|| false)
        .unwrap();
    assert_eq!((out.bytes, out.frames), (TAKE.as_bytes().to_vec(), Some(2)));
    assert_eq!(out.bundle_sha256.as_deref(), Some("ab12".repeat(16).as_str()), "the model the answer names");
    let (first, body) = rx.recv().unwrap();
    assert_eq!(first, "POST /v1/clean?strength=0.5 HTTP/1.1");
    assert_eq!(body, TAKE);
    assert!(rx.recv().is_ok(), "the retry reached the server");
}

#[test]
fn a_header_that_is_no_model_identity_is_ignored() {
    let (base, _rx) = scripted(vec![(200, "x-facedit-bundle-sha256: ../../evil value\r\n", TAKE)]);
    let remote = Remote::new(&base, None, quick(), Duration::from_secs(5)).unwrap();
    let out = remote.process(&Operation::Clean { strength: 1.0 }, &job(TakeFormat::Csv, TakeFormat::Csv), TAKE.as_bytes(), &|| false).unwrap();
    assert_eq!(out.bundle_sha256, None);
}

#[test]
fn a_200_that_is_not_the_take_fails_it() {
    let short = "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,0.1\n";
    for (answer, why) in [("<html>maintenance</html>", "is not"), (short, "1 frames, the take has 2"), ("", "is not")] {
        let (base, _rx) = scripted(vec![(200, "", answer)]);
        let remote = Remote::new(&base, None, quick(), Duration::from_secs(5)).unwrap();
        let err = remote.process(&Operation::Clean { strength: 1.0 }, &job(TakeFormat::Csv, TakeFormat::Csv), TAKE.as_bytes(), &|| false).unwrap_err();
        assert!(err.to_string().contains(why), "{answer:?}: {err}");
    }
}

#[test]
fn client_error_is_not_retried_and_names_the_field() {
    let error = r#"{"error":{"code":"invalid","message":"NaN","field":"frames[3][1]"}}"#;
    let (base, rx) = scripted(vec![(422, "", error), (200, "", "{}")]);
    let remote = Remote::new(&base, None, quick(), Duration::from_secs(5)).unwrap();
    let err = remote.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{}", &|| false).unwrap_err();
    assert_eq!(err.to_string(), "server answered 422: invalid: NaN (field frames[3][1])");
    assert_eq!(rx.recv().unwrap().0, "POST /v1/controls HTTP/1.1");
    assert!(rx.recv_timeout(Duration::from_millis(200)).is_err(), "no second attempt");
}

#[test]
fn connection_refused_is_retried_then_reported() {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port(); // now closed
    let remote = Remote::new(&format!("http://127.0.0.1:{port}"), None, quick(), Duration::from_secs(2)).unwrap();
    let err = remote.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{}", &|| false).unwrap_err();
    assert!(matches!(err, JobError::Unreachable(_)) && err.is_unreachable(), "{err}");
}

/// A stop asked while a take waits to retry (SIGTERM in a pod) ends the take within a slice,
/// with its last error, however many retries and however long the waits.
#[test]
fn a_stop_ends_the_retries_of_a_take_in_flight() {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port(); // now closed
    let patient = RetryPolicy { max_retries: crate::retry::MAX_RETRIES, base: Duration::from_secs(20), cap: Duration::from_secs(20) };
    let remote = Remote::new(&format!("http://127.0.0.1:{port}"), None, patient, Duration::from_secs(2)).unwrap();
    let started = std::time::Instant::now();
    let stop_after = |after: Duration| move || started.elapsed() >= after;
    let err = remote.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{}", &stop_after(Duration::from_millis(300))).unwrap_err();
    assert!(matches!(err, JobError::Unreachable(_)), "{err}");
    assert!(started.elapsed() < Duration::from_secs(2), "stopped within a slice of the stop: {:?}", started.elapsed());
}

/// A protocol error or an answer that cannot be read is no outage: it is not retried and does
/// not count towards --outage-takes.
#[test]
fn a_garbled_answer_is_permanent_and_no_outage() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(stream) = stream else { return };
            let mut reader = BufReader::new(stream);
            let _ = tx.send(read_request(&mut reader).0);
            let _ = reader.get_mut().write_all(b"HTTP/1.1 2x0 garbled\r\ncontent-length: zz\r\n\r\n");
        }
    });
    let remote = Remote::new(&base, None, quick(), Duration::from_secs(5)).unwrap();
    let err = remote.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{}", &|| false).unwrap_err();
    assert!(matches!(err, JobError::Transport(_)) && !err.is_unreachable(), "{err:?}");
    assert_eq!(rx.try_iter().count(), 1, "not retried");
}

/// A 401 says the key was refused when one was given, and that none was given otherwise.
#[test]
fn a_401_says_whether_a_key_was_given() {
    let refused = r#"{"error":{"code":"unauthorized","message":"missing or invalid API key"}}"#;
    for (key, says) in [(Some("k".to_owned()), "the API key of --api-key / FACEDIT_API_KEY was refused"), (None, "no API key given (--api-key / FACEDIT_API_KEY)")] {
        let (base, _rx) = scripted(vec![(401, "www-authenticate: Bearer\r\n", refused)]);
        let remote = Remote::new(&base, key.clone(), quick(), Duration::from_secs(5)).unwrap();
        let err = remote.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{}", &|| false).unwrap_err();
        assert!(err.key_refused().is_some() && err.to_string().contains(says), "{key:?}: {err}");
    }
}

#[test]
fn edit_fills_in_the_animation() {
    let script: EditRequest =
        serde_json::from_str(r#"{"edits":[{"op":"close_mouth","start":0,"end":4}],"mode":"regenerate"}"#).unwrap();
    let csv_body = edit_body(&script, TakeFormat::Csv, b"Timecode\n").unwrap();
    assert_eq!(csv_body.animation_csv.as_deref(), Some("Timecode\n"));
    assert_eq!(csv_body.edits, script.edits);
    let json = br#"{"fps":30.0,"names":["jawOpen"],"frames":[[0.5]]}"#;
    let json_body = edit_body(&script, TakeFormat::Json, json).unwrap();
    assert_eq!(json_body.animation.map(|a| a.names), Some(vec!["jawOpen".to_string()]));
    assert!(edit_body(&script, TakeFormat::Json, b"not json").is_err());
}

#[test]
fn rejects_non_http_urls_and_probes() {
    assert!(Remote::new("https://x", None, quick(), Duration::from_secs(1)).is_err());
    let (base, _rx) = scripted(vec![(200, "", "ok"), (503, "", "no")]);
    assert!(probe(&format!("{base}/readyz"), Duration::from_secs(2)));
    assert!(!probe(&format!("{base}/readyz"), Duration::from_secs(2)));
}

/// What the service does to a key it refuses: answers before reading the upload, and closes.
/// Serves connections until the test ends: a `POST` is refused with `refusals`' next answer
/// (status, extra headers) while there is one, else read and echoed back; a `GET` (the
/// `/v1/version` check) gets `check`. Each request's first line is sent on the channel.
fn refusing(mut refusals: Vec<(u16, &'static str)>, check: (u16, &'static str)) -> (String, mpsc::Receiver<String>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (tx, rx) = mpsc::channel();
    refusals.reverse();
    thread::spawn(move || {
        for stream in listener.incoming() {
            let Ok(stream) = stream else { return };
            let mut reader = BufReader::new(stream);
            let (first, length) = read_head(&mut reader);
            let _ = tx.send(first.clone());
            let refusal = if first.starts_with("GET") { Some(check) } else { refusals.pop() };
            let reply = match refusal {
                Some((status, headers)) => {
                    let body = r#"{"error":{"code":"unauthorized","message":"the API key is not valid"}}"#;
                    format!("HTTP/1.1 {status} X\r\ncontent-length: {}\r\nconnection: close\r\n{headers}\r\n{body}", body.len()).into_bytes()
                }
                None => {
                    let mut body = vec![0; length];
                    reader.read_exact(&mut body).unwrap();
                    let mut reply = format!("HTTP/1.1 200 OK\r\ncontent-length: {length}\r\nconnection: close\r\n\r\n").into_bytes();
                    reply.extend(body);
                    reply
                }
            };
            // Dropped with the upload unread: the client's write breaks (a reset).
            let _ = reader.get_mut().write_all(&reply);
        }
    });
    (base, rx)
}

/// A request's first line and its content length, the headers read and the body not.
fn read_head(reader: &mut BufReader<std::net::TcpStream>) -> (String, usize) {
    let mut first = String::new();
    reader.read_line(&mut first).unwrap();
    let mut length = 0;
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).unwrap();
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            length = v.trim().parse().unwrap();
        }
        if line == "\r\n" || line.is_empty() {
            return (first.trim().to_string(), length);
        }
    }
}

/// A JSON take of about 24 MB: more than loopback buffers hold, so a refused upload breaks.
fn big_take() -> String {
    let frames = "[0.1],".repeat((24 << 20) / 6);
    format!(r#"{{"fps":30.0,"names":["jawOpen"],"frames":[{}]}}"#, frames.trim_end_matches(','))
}

#[test]
fn a_revoked_key_met_mid_upload_is_final_and_named() {
    let (base, rx) = refusing(vec![(401, "www-authenticate: Bearer\r\n")], (401, "www-authenticate: Bearer\r\n"));
    let remote = Remote::new(&base, Some("revoked".into()), quick(), Duration::from_secs(10)).unwrap();
    let take = big_take();
    let err = remote.process(&Operation::Clean { strength: 1.0 }, &job(TakeFormat::Json, TakeFormat::Json), take.as_bytes(), &|| false).unwrap_err();
    assert!(err.key_refused().is_some(), "{err}");
    assert!(err.to_string().contains("FACEDIT_API_KEY"), "{err}");
    let asked: Vec<String> = rx.try_iter().collect();
    assert_eq!(asked, ["POST /v1/clean?strength=1 HTTP/1.1", "GET /v1/version HTTP/1.1"], "not retried");
}

#[test]
fn a_rate_limit_met_mid_upload_waits_its_retry_after() {
    let (base, rx) = refusing(vec![(429, "retry-after: 1\r\n")], (429, "retry-after: 1\r\n"));
    let policy = RetryPolicy { max_retries: 3, base: Duration::from_millis(1), cap: Duration::from_secs(5) };
    let remote = Remote::new(&base, Some("busy".into()), policy, Duration::from_secs(10)).unwrap();
    let (take, started) = (big_take(), std::time::Instant::now());
    let out = remote.process(&Operation::Clean { strength: 1.0 }, &job(TakeFormat::Json, TakeFormat::Json), take.as_bytes(), &|| false).unwrap();
    assert_eq!(out.bytes.len(), take.len());
    assert!(started.elapsed() >= Duration::from_secs(1), "Retry-After waited: {:?}", started.elapsed());
    let asked: Vec<String> = rx.try_iter().map(|line| line.split(' ').next().unwrap_or_default().to_owned()).collect();
    assert_eq!(asked, ["POST", "GET", "POST"]);
}

/// A 503 `timeout` means the take outlasted the server's request timeout (which computes on):
/// it fails the take at once, with no retry adding the same work, and is no sign of an outage.
#[test]
fn a_server_timeout_fails_the_take_without_retry_and_is_no_outage() {
    let timeout = r#"{"error":{"code":"timeout","message":"the request took longer than 1 s","field":null}}"#;
    let (base, rx) = scripted(vec![(503, "retry-after: 0\r\n", timeout), (200, "", TAKE)]);
    let remote = Remote::new(&base, None, quick(), Duration::from_secs(5)).unwrap();
    let err = remote
        .process(&Operation::Clean { strength: 0.5 }, &job(TakeFormat::Csv, TakeFormat::Csv), TAKE.as_bytes(), &|| false)
        .unwrap_err();
    assert!(!err.is_unreachable(), "{err}");
    assert!(err.to_string().contains("503: timeout"), "{err}");
    assert!(rx.recv().is_ok(), "the first attempt reached the server");
    assert!(rx.recv_timeout(Duration::from_millis(500)).is_err(), "no retry was sent");
}
