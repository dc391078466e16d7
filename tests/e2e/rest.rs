//! REST round trips on a real port: JSON and Live Link Face CSV.

use facedit_proto::{self as wire, EditOp, EditRequest};
use facedit_service::pipeline::anim::Animation;
use facedit_service::pipeline::livelink;
use facedit_tests::{animation, model, Server};
use ndarray::Array2;

#[tokio::test]
async fn json_round_trip_controls_synthesize_edit() {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 300, info.fps);
    // The bundle-wide receptive field is the largest of the regions' own.
    let reach = info.regions.iter().map(|r| r.receptive_field).max();
    assert_eq!(reach, Some(info.receptive_field));

    let reply = server.post_json("/v1/controls", &anim, wire::JSON).await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    let curves: wire::ControlCurves = reply.json();
    assert_eq!(curves.frames.len(), 300);
    assert_eq!(
        curves.names,
        info.controls
            .iter()
            .map(|c| c.id.clone())
            .collect::<Vec<_>>()
    );

    let reply = server
        .post_json("/v1/synthesize", &curves, wire::JSON)
        .await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    let synthesized: wire::Animation = reply.json();
    assert_eq!(
        (synthesized.frames.len(), synthesized.names.len()),
        (300, info.channels.len())
    );

    // No edits: the input comes back exactly (preserve mode).
    let req = EditRequest {
        animation: Some(anim.clone()),
        ..Default::default()
    };
    let same: wire::Animation = server.post_json("/v1/edit", &req, wire::JSON).await.json();
    assert_eq!(same, anim);

    // One edit: frames far from it are bit-identical, frames inside it change.
    let req = EditRequest {
        edits: vec![EditOp::CloseMouth {
            start: 140,
            end: 160,
            ramp: 3,
        }],
        ..req
    };
    let edited: wire::Animation = server.post_json("/v1/edit", &req, wire::JSON).await.json();
    assert_eq!(edited.names, anim.names);
    let margin = 2 * info.receptive_field + 2 * info.padding_multiple;
    for t in (0..140 - margin.min(140)).chain(160 + margin..300) {
        assert_eq!(
            edited.frames[t], anim.frames[t],
            "frame {t} is far from the edit"
        );
    }
    assert!(
        (140..160).any(|t| edited.frames[t] != anim.frames[t]),
        "the edit changed nothing"
    );
    server
        .stop(std::time::Duration::from_secs(10))
        .await
        .expect("stop");
}

/// A Live Link Face CSV of `frames` frames: PascalCase channels, two head rotations, timecodes.
pub(crate) fn csv_take(channels: &[String], frames: usize) -> String {
    let mut names: Vec<String> = channels.iter().map(|c| pascal(c)).collect();
    names.extend(["HeadYaw".to_owned(), "HeadPitch".to_owned()]);
    let wire = animation(&names, frames, 60.0);
    let flat: Vec<f32> = wire.frames.iter().flatten().copied().collect();
    let frames = Array2::from_shape_vec((frames, names.len()), flat).expect("shape");
    livelink::write(&Animation {
        fps: 60.0,
        names,
        frames,
        timecodes: None,
        lost: vec![],
        source: None,
    })
    .expect("csv")
}

fn pascal(name: &str) -> String {
    let mut chars = name.chars();
    chars
        .next()
        .map(|c| c.to_uppercase().chain(chars).collect())
        .unwrap_or_default()
}

/// Same names in the same order, same timecodes, rotation columns unchanged.
pub(crate) fn assert_csv_layout_kept(sent: &str, answer: &str) {
    let (sent, answer) = (
        livelink::parse(sent, None).expect("sent"),
        livelink::parse(answer, None).expect("answer"),
    );
    assert_eq!(answer.names, sent.names);
    assert_eq!(answer.timecodes, sent.timecodes);
    assert_eq!(answer.len(), sent.len());
    for rotation in ["HeadYaw", "HeadPitch"] {
        let c = sent
            .names
            .iter()
            .position(|n| n == rotation)
            .expect("rotation column");
        assert_eq!(
            answer.frames.column(c),
            sent.frames.column(c),
            "{rotation} changed"
        );
    }
}

#[tokio::test]
async fn csv_round_trip_keeps_timecodes_and_rotations() {
    let server = Server::start().await;
    let info = model(&server).await;
    let take = csv_take(&info.channels, 180);

    let headers = [("content-type", "text/csv"), ("accept", "text/csv")];
    let reply = server
        .request(
            "POST",
            "/v1/clean?strength=0.5",
            &headers,
            take.clone().into_bytes(),
        )
        .await
        .expect("clean");
    assert_eq!(reply.status, 200, "{}", reply.text());
    assert!(reply.headers["content-type"]
        .to_str()
        .unwrap_or("")
        .starts_with("text/csv"));
    assert_csv_layout_kept(&take, &reply.text());

    let req = EditRequest {
        animation_csv: Some(take.clone()),
        edits: vec![EditOp::InsertBlink {
            start: 60,
            end: 80,
            ramp: 0,
        }],
        ..Default::default()
    };
    let reply = server.post_json("/v1/edit", &req, "text/csv").await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    assert_csv_layout_kept(&take, &reply.text());

    // The same CSV as JSON in, JSON out: the timecodes travel in the JSON body too, and a
    // synthesis from the curves writes them back (controls | synthesize keeps the timing).
    let headers = [("content-type", "text/csv"), ("accept", "application/json")];
    let reply = server
        .request("POST", "/v1/controls", &headers, take.clone().into_bytes())
        .await
        .expect("controls");
    assert_eq!(reply.status, 200, "{}", reply.text());
    let curves = reply.json::<wire::ControlCurves>();
    assert_eq!(curves.frames.len(), 180);
    let sent = livelink::parse(&take, None).expect("take");
    assert_eq!(curves.timecodes, sent.timecodes);
    let reply = server.post_json("/v1/synthesize", &curves, "text/csv").await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    let synthesized = livelink::parse(&reply.text(), None).expect("synthesized CSV");
    assert_eq!(synthesized.timecodes, sent.timecodes);
    server
        .stop(std::time::Duration::from_secs(10))
        .await
        .expect("stop");
}

#[tokio::test]
async fn operational_routes() {
    let server = Server::start().await;
    assert_eq!(server.get("/healthz").await.status, 200);
    let ready = server.get("/readyz").await;
    assert_eq!(
        (ready.status, ready.json::<wire::Readiness>().ready),
        (200, true)
    );
    let version: wire::VersionInfo = server.get("/v1/version").await.json();
    assert_eq!(version.api, wire::API_VERSION);
    let bundle = version.bundle.expect("a loaded bundle");
    if let Some(recorded) = facedit_tests::bundle_manifest_sha256() {
        assert_eq!(bundle.sha256, recorded, "the bundle's identity is its manifest's SHA-256");
    }
    // Every answer names the model behind it, errors included.
    let model = server.get("/v1/model").await;
    assert_eq!(model.headers.get(wire::BUNDLE_HEADER).and_then(|v| v.to_str().ok()), Some(bundle.sha256.as_str()));
    let missing = server.get("/v1/missing").await;
    assert_eq!(missing.status, 404);
    assert_eq!(
        missing.json::<wire::ErrorBody>().error.code,
        wire::ErrorCode::NotFound
    );
    assert!(missing.headers.contains_key("x-request-id"));
    assert!(missing.headers.contains_key(wire::BUNDLE_HEADER));
    let metrics = server.get("/metrics").await.text();
    assert!(
        metrics.contains("facedit_http_request_duration_seconds"),
        "{metrics}"
    );
    server
        .stop(std::time::Duration::from_secs(10))
        .await
        .expect("stop");
}

/// Reads until the server closes the connection (or `limit` passes); returns what it sent and
/// whether it closed.
async fn read_until_closed(tcp: &mut tokio::net::TcpStream, limit: std::time::Duration) -> (Vec<u8>, bool) {
    use tokio::io::AsyncReadExt;
    let mut got = Vec::new();
    let mut buf = [0u8; 1024];
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(deadline, tcp.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (got, true),
            Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
            Err(_) => return (got, false),
        }
    }
}

#[tokio::test]
async fn stalled_and_idle_connections_are_closed_after_the_header_timeout() {
    use tokio::io::AsyncWriteExt;
    let config = facedit_service::config::Config {
        header_read_timeout_secs: 1,
        ..facedit_service::config::Config::from_defaults()
    };
    let server = Server::start_with(config).await;
    let limit = std::time::Duration::from_secs(5);
    // Half a request, then silence (slowloris): the server gives up on it.
    let mut stalled = tokio::net::TcpStream::connect(server.addr).await.expect("connect");
    stalled.write_all(b"POST /v1/edit HTTP/1.1\r\nHost: x\r\nContent-Le").await.expect("write");
    let (_, closed) = read_until_closed(&mut stalled, limit).await;
    assert!(closed, "a stalled request was still open after {limit:?}");
    // A keep-alive connection is answered, then closed once it has been idle as long.
    let mut idle = tokio::net::TcpStream::connect(server.addr).await.expect("connect");
    idle.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n").await.expect("write");
    let (answer, closed) = read_until_closed(&mut idle, limit).await;
    assert!(answer.starts_with(b"HTTP/1.1 200"), "{}", String::from_utf8_lossy(&answer));
    assert!(closed, "an idle keep-alive connection was still open after {limit:?}");
    // Meanwhile (and after) the server serves as usual.
    assert_eq!(server.get("/healthz").await.status, 200);
    server.stop(std::time::Duration::from_secs(10)).await.expect("stop");
}

/// On every real take: no edits, or a clean at strength 0, answer the CSV exactly as it came
/// (header spelling, digits, lost rows, line endings); an edit changes only the rows it reaches.
#[tokio::test]
async fn a_real_csv_comes_back_byte_for_byte_where_nothing_changed() {
    let takes = facedit_service::pipeline::data_dir().join("takes");
    if !takes.is_dir() {
        eprintln!("skipping: no takes at {}", takes.display());
        return;
    }
    let mut files = csv_files(&takes);
    files.sort();
    assert!(files.len() >= 10, "the data README lists 18 takes: {files:?}");
    let server = Server::start().await;
    let headers = [("content-type", "text/csv"), ("accept", "text/csv")];
    for file in files {
        let take = std::fs::read_to_string(&file).expect("take");
        let clean0 = server.request("POST", "/v1/clean?strength=0", &headers, take.clone().into_bytes()).await.expect("clean");
        assert_eq!(clean0.status, 200, "{}: {}", file.display(), clean0.text());
        assert!(clean0.text() == take, "{}: strength 0 changed the text", file.display());
        let req = EditRequest { animation_csv: Some(take.clone()), edits: vec![EditOp::InsertBlink { start: 10, end: 14, ramp: 0 }], ..Default::default() };
        let edited = server.post_json("/v1/edit", &req, "text/csv").await;
        assert_eq!(edited.status, 200, "{}: {}", file.display(), edited.text());
        let (sent, got) = (take.lines().collect::<Vec<_>>(), edited.text());
        let got: Vec<&str> = got.lines().collect();
        assert_eq!(got.len(), sent.len(), "{}: every row comes back", file.display());
        assert_eq!(got[0], sent[0], "{}: the header as it was", file.display());
        let changed = sent.iter().zip(&got).filter(|(a, b)| a != b).count();
        assert!(changed > 0 && changed < sent.len() / 2, "{}: {changed} of {} rows changed by a blink at the start", file.display(), sent.len());
    }
    server.stop(std::time::Duration::from_secs(10)).await.expect("stop");
}

/// The `.csv` files under `dir`, at any depth.
fn csv_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let entries = std::fs::read_dir(dir).into_iter().flatten().flatten().map(|e| e.path());
    entries
        .flat_map(|p| if p.is_dir() { csv_files(&p) } else { vec![p].into_iter().filter(|p| p.extension().is_some_and(|x| x == "csv")).collect() })
        .collect()
}

/// A client that asks for a large answer and then stops reading holds its connection; shutdown
/// must not wait for it past the request timeout plus the grace (k8s counts on that budget).
#[tokio::test]
async fn shutdown_drops_a_client_that_stopped_reading_after_the_drain_limit() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let config = facedit_service::config::Config {
        request_timeout_secs: 8,
        shutdown_grace_secs: 1,
        ..facedit_service::config::Config::from_defaults()
    };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    // Curves for a long take; their synthesis answers every channel (about 5 MB of JSON).
    let reply = server
        .post_json("/v1/controls", &animation(&info.channels, 10_000, info.fps), wire::JSON)
        .await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    let body = reply.body.to_vec();
    let socket = tokio::net::TcpSocket::new_v4().expect("socket");
    socket.set_recv_buffer_size(4096).expect("rcvbuf");
    let mut tcp = socket.connect(server.addr).await.expect("connect");
    let head = format!(
        "POST /v1/synthesize HTTP/1.1\r\nHost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
        body.len()
    );
    tcp.write_all(head.as_bytes()).await.expect("write head");
    tcp.write_all(&body).await.expect("write body");
    // The answer starts, then this client reads no more of it (the socket stays open).
    let mut start = [0u8; 200];
    tcp.read_exact(&mut start).await.expect("read");
    assert!(start.starts_with(b"HTTP/1.1 200"), "{}", String::from_utf8_lossy(&start));
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let began = std::time::Instant::now();
    server.stop(std::time::Duration::from_secs(20)).await.expect("stop");
    assert!(began.elapsed() < std::time::Duration::from_secs(11), "shutdown took {:?}", began.elapsed());
    drop(tcp);
}
