//! WebSocket sessions on a real port: streaming, binary frames, errors, folding, limits, shutdown.

use std::collections::BTreeSet;
use std::time::Duration;

use facedit_proto::{
    self as wire, ClientMessage, EditOp, ErrorCode, ServerMessage, SessionOptions,
};
use facedit_service::config::Config;
use facedit_tests::{animation, model, Client, Error, Received, Server};

/// What one computed edit sent: its `done` and the frames before it.
struct Computed {
    seq: u64,
    folded: Vec<u64>,
    changed: BTreeSet<usize>,
}

/// Opens a session on `anim`; returns the `opened` fields that the tests check.
async fn open(
    client: &mut Client,
    anim: &wire::Animation,
    options: SessionOptions,
) -> Result<(usize, usize), Error> {
    let msg = ClientMessage::Open {
        animation: Some(anim.clone()),
        animation_csv: None,
        options,
    };
    client.send(&msg).await?;
    match client.recv_json().await? {
        ServerMessage::Opened {
            frames,
            names,
            window_frames,
            controls,
            session,
            bundle_sha256,
            ..
        } => {
            assert_eq!(names, anim.names);
            assert_eq!(controls.frames.len(), anim.frames.len());
            assert!(!session.is_empty());
            assert!(bundle_sha256.len() == 64 && bundle_sha256.chars().all(|c| c.is_ascii_hexdigit()), "opened names the model: {bundle_sha256:?}");
            Ok((frames, window_frames))
        }
        other => Err(format!("expected opened, got {other:?}").into()),
    }
}

/// Reads `frames` (JSON or binary) up to the next `done`, writing them into `local`.
async fn computed(
    client: &mut Client,
    local: &mut [Vec<f32>],
    window: usize,
) -> Result<Computed, Error> {
    let (mut changed, mut seqs) = (BTreeSet::new(), BTreeSet::new());
    loop {
        let (seq, start, rows) = match client.recv().await? {
            Received::Json(ServerMessage::Frames {
                seq,
                start,
                end,
                weights,
            }) => {
                assert_eq!(weights.len(), end - start);
                (seq, start, weights)
            }
            Received::Binary(b) => {
                let rows = b
                    .weights
                    .chunks(b.channels as usize)
                    .map(<[f32]>::to_vec)
                    .collect::<Vec<_>>();
                assert_eq!(rows.len(), (b.end - b.start) as usize);
                (b.seq, b.start as usize, rows)
            }
            Received::Json(ServerMessage::Done {
                seq,
                folded,
                changed_frames,
            }) => {
                assert!(
                    seqs.iter().all(|s| *s == seq),
                    "frames of {seqs:?} before done {seq}"
                );
                assert_eq!(changed_frames, changed.len());
                return Ok(Computed {
                    seq,
                    folded,
                    changed,
                });
            }
            other => return Err(format!("expected frames or done, got {other:?}").into()),
        };
        assert!(
            rows.len() <= window && !rows.is_empty(),
            "window of {} frames",
            rows.len()
        );
        seqs.insert(seq);
        for (i, row) in rows.into_iter().enumerate() {
            assert!(changed.insert(start + i), "frame {} sent twice", start + i);
            local[start + i] = row;
        }
    }
}

/// The session's whole current animation.
async fn export(client: &mut Client, seq: u64) -> Result<wire::Animation, Error> {
    client
        .send(&ClientMessage::Export {
            seq,
            format: wire::ExportFormat::Json,
        })
        .await?;
    match client.recv_json().await? {
        ServerMessage::Exported {
            seq: s,
            animation: Some(anim),
            ..
        } if s == seq => Ok(anim),
        other => Err(format!("expected exported {seq}, got {other:?}").into()),
    }
}

fn offset(control: &str, start: usize, end: usize, amount: f32) -> EditOp {
    EditOp::Offset {
        control: control.into(),
        start,
        end,
        amount,
        ramp: 2,
    }
}

fn edit(seq: u64, op: EditOp) -> ClientMessage {
    ClientMessage::Edit {
        seq,
        ops: vec![op],
        locks: None,
    }
}

#[tokio::test]
async fn session_streams_changed_frames_of_several_edits() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 240, info.fps);
    let mut client = server.session().await?;
    let (frames, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    assert_eq!(frames, 240);
    let control = info.controls[0].id.clone();
    let margin = 2 * info.receptive_field + 2 * info.padding_multiple + 4;
    let edits = [
        (1, offset(&control, 20, 60, 0.3), 20..60),
        (
            2,
            EditOp::CloseMouth {
                start: 100,
                end: 140,
                ramp: 3,
            },
            100..140,
        ),
        (
            3,
            EditOp::InsertBlink {
                start: 180,
                end: 200,
                ramp: 0,
            },
            180..200,
        ),
    ];
    let mut local = anim.frames.clone();
    for (seq, op, range) in edits {
        client.send(&edit(seq, op)).await?;
        let done = computed(&mut client, &mut local, window).await?;
        assert_eq!((done.seq, done.folded.as_slice()), (seq, &[][..]));
        assert!(!done.changed.is_empty(), "edit {seq} changed nothing");
        // Only the edit range plus the receptive field is recomputed.
        assert!(
            done.changed
                .iter()
                .all(|t| t + margin >= range.start && *t < range.end + margin),
            "{:?}",
            done.changed
        );
    }
    // The streamed frames rebuild exactly the animation the session holds.
    assert_eq!(export(&mut client, 4).await?.frames, local);
    client.close().await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn a_session_opens_on_csv_and_exports_csv() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let take = crate::rest::csv_take(&info.channels, 90);
    let msg = ClientMessage::Open {
        animation: None,
        animation_csv: Some(take.clone()),
        options: SessionOptions::default(),
    };
    let mut client = server.session().await?;
    client.send(&msg).await?;
    let ServerMessage::Opened {
        frames,
        window_frames,
        bundle_sha256,
        ..
    } = client.recv_json().await?
    else {
        return Err("expected opened".into());
    };
    assert_eq!(frames, 90);
    if let Some(recorded) = facedit_tests::bundle_manifest_sha256() {
        assert_eq!(bundle_sha256, recorded, "opened names the session's model");
    }
    let mut local = vec![Vec::new(); frames];
    client
        .send(&edit(
            1,
            EditOp::InsertBlink {
                start: 30,
                end: 45,
                ramp: 0,
            },
        ))
        .await?;
    computed(&mut client, &mut local, window_frames).await?;
    client
        .send(&ClientMessage::Export {
            seq: 2,
            format: wire::ExportFormat::Csv,
        })
        .await?;
    match client.recv_json().await? {
        ServerMessage::Exported {
            seq: 2,
            csv: Some(csv),
            animation: None,
        } => crate::rest::assert_csv_layout_kept(&take, &csv),
        other => return Err(format!("expected a CSV export, got {other:?}").into()),
    }
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn bad_messages_get_an_error_and_the_session_stays_open() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 64, info.fps);
    let mut client = server.session().await?;
    client
        .send(&edit(
            1,
            EditOp::CloseMouth {
                start: 0,
                end: 4,
                ramp: 0,
            },
        ))
        .await?;
    assert!(
        matches!(
            client.recv_json().await?,
            ServerMessage::Error { seq: Some(1), .. }
        ),
        "edit before open"
    );
    let (_, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    let cases = [
        (
            edit(2, offset("nose_length", 0, 4, 1.0)),
            ErrorCode::Invalid,
            Some("ops[0].control"),
        ),
        (
            edit(
                3,
                EditOp::CloseMouth {
                    start: 10,
                    end: 65,
                    ramp: 0,
                },
            ),
            ErrorCode::Invalid,
            Some("ops[0].end"),
        ),
    ];
    for (msg, code, field) in cases {
        client.send(&msg).await?;
        match client.recv_json().await? {
            ServerMessage::Error { error, .. } => {
                assert_eq!((error.code, error.field.as_deref()), (code, field))
            }
            other => return Err(format!("expected error, got {other:?}").into()),
        }
    }
    client
        .send_raw(r#"{"type": "edit", "seq": 4, "ops": 7}"#)
        .await?;
    match client.recv_json().await? {
        ServerMessage::Error { seq, error } => {
            assert_eq!((seq, error.code), (Some(4), ErrorCode::BadRequest))
        }
        other => return Err(format!("expected error, got {other:?}").into()),
    }
    // An op that does not parse is named by its index and field (serde alone loses the path).
    let bad_op = r#"{"type": "edit", "seq": 7, "ops": [{"op": "close_mouth", "start": 1, "end": 2}, {"op": "set", "control": "x", "start": -1, "end": 2}]}"#;
    client.send_raw(bad_op).await?;
    match client.recv_json().await? {
        ServerMessage::Error { seq, error } => {
            assert_eq!((seq, error.code, error.field.as_deref()), (Some(7), ErrorCode::BadRequest, Some("ops[1].start")))
        }
        other => return Err(format!("expected error, got {other:?}").into()),
    }
    // Still open, state unchanged by the refused edits.
    assert_eq!(export(&mut client, 5).await?.frames, anim.frames);
    let mut local = anim.frames.clone();
    client
        .send(&edit(
            6,
            EditOp::CloseMouth {
                start: 10,
                end: 30,
                ramp: 2,
            },
        ))
        .await?;
    assert_eq!(computed(&mut client, &mut local, window).await?.seq, 6);
    // An edit whose seq is not past the last accepted one is refused and changes nothing.
    let before = export(&mut client, 7).await?.frames;
    for seq in [6, 2] {
        client.send(&edit(seq, offset("lips_inner_vertical", 40, 50, 0.5))).await?;
        match client.recv_json().await? {
            ServerMessage::Error { seq: got, error } => {
                assert_eq!((got, error.code, error.field.as_deref()), (Some(seq), ErrorCode::Invalid, Some("seq")))
            }
            other => return Err(format!("expected error, got {other:?}").into()),
        }
    }
    assert_eq!(export(&mut client, 8).await?.frames, before);
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn binary_frames_carry_the_same_weights() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 128, info.fps);
    let mut client = server.session().await?;
    let options = SessionOptions {
        binary: true,
        window_frames: Some(16),
        ..Default::default()
    };
    let (_, window) = open(&mut client, &anim, options).await?;
    assert_eq!(window, 16);
    let mut local = anim.frames.clone();
    client
        .send(&edit(
            1,
            EditOp::CloseMouth {
                start: 40,
                end: 80,
                ramp: 4,
            },
        ))
        .await?;
    let done = computed(&mut client, &mut local, window).await?;
    assert!(
        done.changed.len() > 16,
        "several windows expected, got {}",
        done.changed.len()
    );
    assert_eq!(export(&mut client, 2).await?.frames, local);
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn a_burst_of_edits_is_folded() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 300, info.fps);
    let mut client = server.session().await?;
    let (_, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    let control = info.controls[0].id.clone();
    let ops: Vec<EditOp> = (0..20)
        .map(|i| offset(&control, 10 * i, 10 * i + 40, 0.02))
        .collect();
    let burst: Vec<ClientMessage> = ops
        .iter()
        .zip(1..)
        .map(|(op, seq)| edit(seq, op.clone()))
        .collect();
    client.burst(&burst).await?;
    let (mut seen, mut computes, mut local) = (BTreeSet::new(), 0, anim.frames.clone());
    while !seen.contains(&20) {
        let done = computed(&mut client, &mut local, window).await?;
        computes += 1;
        assert!(
            done.folded.iter().all(|s| *s < done.seq),
            "folded {:?} into {}",
            done.folded,
            done.seq
        );
        seen.insert(done.seq);
        seen.extend(done.folded);
    }
    assert_eq!(seen, (1..=20).collect(), "every edit is done or folded");
    assert!(
        computes < 20,
        "a burst of 20 edits was computed {computes} times"
    );
    let state = export(&mut client, 21).await?;
    assert_eq!(state.frames, local);
    // Folding loses nothing: the same edits in one REST request give the same animation.
    let req = wire::EditRequest {
        animation: Some(anim),
        edits: ops,
        ..Default::default()
    };
    let rest: wire::Animation = server.post_json("/v1/edit", &req, wire::JSON).await.json();
    let worst = rest
        .frames
        .iter()
        .flatten()
        .zip(state.frames.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-4, "session and REST differ by {worst}");
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn limits_on_sessions_and_message_rate() -> Result<(), Error> {
    let config = Config {
        max_sessions: 1,
        session_messages_per_sec: 3,
        ..Config::from_defaults()
    };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let mut client = server.session().await?;
    match tokio_tungstenite::connect_async(format!("ws://{}/v1/session", server.addr)).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(res)) => assert_eq!(res.status(), 503),
        other => {
            return Err(format!("a second session was let in: {:?}", other.map(|_| ())).into())
        }
    }
    open(
        &mut client,
        &animation(&info.channels, 32, info.fps),
        SessionOptions::default(),
    )
    .await?;
    let exports: Vec<ClientMessage> = (1..=5)
        .map(|seq| ClientMessage::Export {
            seq,
            format: wire::ExportFormat::Csv,
        })
        .collect();
    client.burst(&exports).await?;
    let mut limited = Vec::new();
    for _ in 0..5 {
        if let ServerMessage::Error { seq, error } = client.recv_json().await? {
            assert_eq!(error.code, ErrorCode::RateLimited);
            limited.extend(seq);
        }
    }
    assert!(
        !limited.is_empty(),
        "5 messages at once passed a limit of 3 per second"
    );
    tokio::time::sleep(Duration::from_millis(1100)).await;
    export(&mut client, 9).await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn no_inference_slot_answers_busy_and_leaves_the_state_alone() -> Result<(), Error> {
    let config = Config {
        inference_concurrency: 1,
        queue_timeout_ms: 20,
        ..Config::from_defaults()
    };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 64, info.fps);
    let mut client = server.session().await?;
    let (_, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    let held = server.state.inference.acquire().await?;
    client
        .send(&edit(
            1,
            EditOp::CloseMouth {
                start: 10,
                end: 30,
                ramp: 2,
            },
        ))
        .await?;
    match client.recv_json().await? {
        ServerMessage::Busy {
            seq,
            retry_after_ms,
        } => assert!(seq == 1 && retry_after_ms > 0),
        other => return Err(format!("expected busy, got {other:?}").into()),
    }
    let refused = server.post_json("/v1/controls", &anim, wire::JSON).await;
    assert_eq!(refused.status, 503);
    assert_eq!(
        refused.json::<wire::ErrorBody>().error.code,
        ErrorCode::Overloaded
    );
    assert_eq!(
        export(&mut client, 2).await?.frames,
        anim.frames,
        "a busy edit changed the state"
    );
    drop(held);
    let mut local = anim.frames.clone();
    client
        .send(&edit(
            3,
            EditOp::CloseMouth {
                start: 10,
                end: 30,
                ramp: 2,
            },
        ))
        .await?;
    assert_eq!(computed(&mut client, &mut local, window).await?.seq, 3);
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn shutdown_closes_open_sessions_with_1001_and_waits_for_them() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let mut client = server.session().await?;
    open(
        &mut client,
        &animation(&info.channels, 32, info.fps),
        SessionOptions::default(),
    )
    .await?;
    let state = server.state.clone();
    let stopping = tokio::spawn(server.stop(Duration::from_secs(10)));
    match client.recv().await? {
        Received::Close(code) => assert_eq!(code, Some(1001)),
        other => return Err(format!("expected Close 1001, got {other:?}").into()),
    }
    // Reading on answers the server's Close, which lets its session end.
    while let Ok(msg) = client.recv().await {
        assert!(matches!(msg, Received::Close(_)), "{msg:?} after Close");
    }
    stopping.await??;
    assert!(!state.is_ready());
    assert!(state.tracker.is_empty(), "a session outlived run");
    Ok(())
}

#[tokio::test]
async fn a_socket_that_never_opens_is_closed_and_frees_its_slot() -> Result<(), Error> {
    let config = Config {
        max_sessions: 1,
        session_open_timeout_secs: 1,
        ..Config::from_defaults()
    };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let mut idle = server.session().await?;
    match idle.recv().await? {
        Received::Close(code) => assert_eq!(code, Some(1008)),
        _ => return Err("an unopened socket got a message other than Close".into()),
    }
    // The slot is given back once the socket is gone: a real editor then gets in and works.
    drop(idle);
    let mut client = session_once_free(&server).await.ok_or("the unopened socket's slot was never given back")?;
    open(
        &mut client,
        &animation(&info.channels, 32, info.fps),
        SessionOptions::default(),
    )
    .await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

/// A new session once a slot is free again (tried for 5 s), or None.
async fn session_once_free(server: &Server) -> Option<Client> {
    for _ in 0..50 {
        if let Ok(c) = server.session().await {
            return Some(c);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    None
}

#[tokio::test]
async fn a_model_that_throws_fails_the_edit_not_the_session() -> Result<(), Error> {
    use facedit_service::pipeline::testutil::{faulty_engine, Fault};
    use std::sync::atomic::{AtomicU8, Ordering};
    use std::sync::Arc;
    let switch = Arc::new(AtomicU8::new(Fault::None as u8));
    let server = Server::start_on(Config::from_defaults(), faulty_engine(switch.clone())).await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 128, info.fps);
    let mut client = server.session().await?;
    let (_, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    let mut local = anim.frames.clone();
    let control = info.controls[0].id.clone();
    let ops = vec![
        EditOp::CloseMouth { start: 10, end: 40, ramp: 2 },
        offset(&control, 50, 70, 0.05),
        offset(&control, 80, 100, -0.05),
        offset(&control, 20, 30, 0.02),
    ];
    let faults = [Fault::None, Fault::Panic, Fault::NonFinite, Fault::None];
    for (seq, (op, fault)) in (1..).zip(ops.iter().zip(faults)) {
        switch.store(fault as u8, Ordering::SeqCst);
        client.send(&edit(seq, op.clone())).await?;
        if fault == Fault::None {
            assert_eq!(computed(&mut client, &mut local, window).await?.seq, seq);
            continue;
        }
        match client.recv_json().await? {
            ServerMessage::Error { seq: Some(s), error } if s == seq => {
                assert_eq!(error.code, ErrorCode::Internal, "{}", error.message)
            }
            other => return Err(format!("{fault:?}: expected an internal error for {seq}, got {other:?}").into()),
        }
    }
    // The failed edits were accepted: once the model works again they are in the animation,
    // which equals the same four edits in one REST request.
    let state = export(&mut client, 5).await?;
    assert_eq!(state.frames, local);
    let req = wire::EditRequest { animation: Some(anim), edits: ops, ..Default::default() };
    let rest: wire::Animation = server.post_json("/v1/edit", &req, wire::JSON).await.json();
    let worst = rest.frames.iter().flatten().zip(state.frames.iter().flatten()).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
    assert!(worst < 1e-4, "session and REST differ by {worst}");
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn open_sessions_share_a_budget_of_frames() -> Result<(), Error> {
    let config = Config { session_frames_budget: 100, ..Config::from_defaults() };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let take = animation(&info.channels, 64, info.fps);
    let mut first = server.session().await?;
    open(&mut first, &take, SessionOptions::default()).await?;
    // 64 + 64 frames > 100: the second open is refused, and its socket stays usable.
    let mut second = server.session().await?;
    let msg = ClientMessage::Open { animation: Some(take.clone()), animation_csv: None, options: SessionOptions::default() };
    second.send(&msg).await?;
    match second.recv_json().await? {
        ServerMessage::Error { error, .. } => assert_eq!(error.code, ErrorCode::TooManySessions, "{}", error.message),
        other => return Err(format!("expected a budget error, got {other:?}").into()),
    }
    // A take that fits in what is left opens; once the first session ends, a full one does too.
    let mut small = server.session().await?;
    open(&mut small, &animation(&info.channels, 30, info.fps), SessionOptions::default()).await?;
    drop(first);
    let mut opened = false;
    for _ in 0..50 {
        second.send(&msg).await?;
        match second.recv_json().await? {
            ServerMessage::Opened { .. } => {
                opened = true;
                break;
            }
            ServerMessage::Error { .. } => tokio::time::sleep(Duration::from_millis(100)).await,
            other => return Err(format!("unexpected {other:?}").into()),
        }
    }
    assert!(opened, "the first session's frames were never given back");
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn tracking_lost_rows_are_charged_like_frames() -> Result<(), Error> {
    let config = Config { session_frames_budget: 100, ..Config::from_defaults() };
    let server = Server::start_with(config).await;
    // 30 frames, then `lost` tracking-lost rows: each stretches the timeline the passes span.
    let take = |lost: usize| {
        let mut csv = String::from("Timecode,BlendShapeCount,JawOpen\n");
        for t in 0..30 + lost {
            let tc = format!("00:00:{:02}:{:02}.000", t / 60, t % 60);
            csv.push_str(&if t < 30 { format!("{tc},1,0.5\n") } else { format!("{tc},0\n") });
        }
        ClientMessage::Open { animation: None, animation_csv: Some(csv), options: SessionOptions::default() }
    };
    let mut over = server.session().await?;
    over.send(&take(80)).await?;
    match over.recv_json().await? {
        ServerMessage::Error { error, .. } => assert_eq!(error.code, ErrorCode::TooManySessions, "{}", error.message),
        other => return Err(format!("110 rows against a budget of 100: expected a refusal, got {other:?}").into()),
    }
    over.send(&take(60)).await?;
    assert!(matches!(over.recv_json().await?, ServerMessage::Opened { frames: 30, .. }), "90 rows fit");
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

/// A server with a 64 KiB message limit and an opened session that has just sent an edit (seq
/// 7) padded to `bytes` of text and been answered `payload_too_large`, with the edit's seq when
/// the message was read whole (`seq`).
async fn refused_oversized(bytes: usize, seq: Option<u64>) -> Result<(Server, Client), Error> {
    let config = Config { max_body_bytes: 64 * 1024, ..Config::from_defaults() };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let mut client = server.session().await?;
    open(&mut client, &animation(&info.channels, 16, info.fps), SessionOptions::default()).await?;
    let head = r#"{"type":"edit","seq":7,"ops":[],"pad":""#;
    client.send_raw(&format!("{head}{}\"}}", "x".repeat(bytes - head.len() - 2))).await?;
    match client.recv().await? {
        Received::Json(ServerMessage::Error { seq: told, error }) if told == seq => assert_eq!(error.code, ErrorCode::PayloadTooLarge),
        other => return Err(format!("expected payload_too_large for seq {seq:?}, got {other:?}").into()),
    }
    Ok((server, client))
}

#[tokio::test]
async fn a_message_over_the_size_limit_gets_an_error_and_the_session_stays_open() -> Result<(), Error> {
    let (server, mut client) = refused_oversized(70 * 1024, Some(7)).await?;
    export(&mut client, 1).await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn a_message_far_over_the_size_limit_is_told_and_closes_with_1009() -> Result<(), Error> {
    let (server, mut client) = refused_oversized(100 * 1024, None).await?;
    match client.recv().await? {
        Received::Close(code) => assert_eq!(code, Some(1009)),
        other => return Err(format!("expected Close 1009, got {other:?}").into()),
    }
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

/// A server with `config` and a session opened on a `frames`-frame animation.
async fn opened(config: Config, frames: usize) -> Result<(Server, Client), Error> {
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let mut client = server.session().await?;
    open(&mut client, &animation(&info.channels, frames, info.fps), SessionOptions::default()).await?;
    Ok((server, client))
}

#[tokio::test]
async fn a_client_that_answers_no_ping_is_closed_and_frees_its_slot() -> Result<(), Error> {
    let config = Config { max_sessions: 1, session_ping_secs: 1, ..Config::from_defaults() };
    let (server, mut client) = opened(config, 16).await?;
    // Reading answers the pings: three intervals later the session still works.
    let quiet = tokio::time::timeout(Duration::from_millis(3200), client.recv()).await;
    assert!(quiet.is_err(), "the server sent something other than pings: {quiet:?}");
    export(&mut client, 1).await?;
    // Not reading (a hung peer) answers none: the server closes it and gives the slot back.
    tokio::time::sleep(Duration::from_millis(3500)).await;
    match client.recv().await? {
        Received::Close(code) => assert_eq!(code, Some(1001)),
        other => return Err(format!("expected Close 1001, got {other:?}").into()),
    }
    drop(client);
    session_once_free(&server).await.ok_or("the silent client's slot was never given back")?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn a_client_that_stops_reading_while_frames_stream_frees_its_slot() -> Result<(), Error> {
    let config = Config { max_sessions: 1, session_ping_secs: 1, ..Config::from_defaults() };
    let frames = 8000;
    let (server, mut client) = opened(config, frames).await?;
    // Whole-take edits stream megabytes of frames the client never reads: the server's sends
    // wait on full buffers, where no ping is checked.
    for seq in 1..=20u64 {
        let amount = if seq % 2 == 0 { 0.1 } else { -0.1 };
        client.send(&edit(seq, offset("lips_inner_vertical", 0, frames, amount))).await?;
    }
    session_once_free(&server).await.ok_or("a client that stopped reading kept its slot")?;
    drop(client);
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn binary_messages_count_against_the_rate_limit_and_window_0_is_refused() -> Result<(), Error> {
    let config = Config { session_messages_per_sec: 5, ..Config::from_defaults() };
    let server = Server::start_with(config).await;
    let info = model(&server).await;
    let mut client = server.session().await?;
    let anim = animation(&info.channels, 16, info.fps);
    let options = SessionOptions { window_frames: Some(0), ..Default::default() };
    client.send(&ClientMessage::Open { animation: Some(anim), animation_csv: None, options }).await?;
    match client.recv_json().await? {
        ServerMessage::Error { error, .. } => assert_eq!(error.field.as_deref(), Some("options.window_frames")),
        other => return Err(format!("expected error, got {other:?}").into()),
    }
    client.burst_binary(20).await?;
    let mut codes = Vec::new();
    for _ in 0..20 {
        match client.recv_json().await? {
            ServerMessage::Error { error, .. } => codes.push(error.code),
            other => return Err(format!("expected error, got {other:?}").into()),
        }
    }
    let limited = codes.iter().filter(|c| **c == ErrorCode::RateLimited).count();
    assert!(limited >= 10, "only {limited} of 20 binary messages were rate-limited at 5/s: {codes:?}");
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn a_client_slow_to_read_a_long_export_is_not_taken_for_silent() -> Result<(), Error> {
    let config = Config { session_ping_secs: 1, ..Config::from_defaults() };
    // A JSON export of ~16 MB: more than the socket buffers hold, so the server's send waits on
    // the client, which does not read for 3.5 s (two ping intervals and more).
    let (server, mut client) = opened(config, 28_000).await?;
    client.send(&ClientMessage::Export { seq: 1, format: wire::ExportFormat::Json }).await?;
    tokio::time::sleep(Duration::from_millis(3500)).await;
    match client.recv().await? {
        Received::Json(ServerMessage::Exported { seq: 1, .. }) => {}
        other => return Err(format!("expected the export, got {other:?}").into()),
    }
    // Reading again answers the pings: the session is not closed as silent.
    let quiet = tokio::time::timeout(Duration::from_millis(2500), client.recv()).await;
    assert!(quiet.is_err(), "the server sent something other than pings: {quiet:?}");
    export(&mut client, 2).await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}

#[tokio::test]
async fn locks_stay_until_an_edit_sends_others_and_an_empty_list_clears_them() -> Result<(), Error> {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 240, info.fps);
    let jaw = anim.names.iter().position(|n| n == "jawOpen").ok_or("no jawOpen")?;
    let jaw_at = |a: &wire::Animation| a.frames[20..60].iter().map(|row| row[jaw]).collect::<Vec<_>>();
    let mut client = server.session().await?;
    let (_, window) = open(&mut client, &anim, SessionOptions::default()).await?;
    let lock = wire::Lock { channels: vec!["jawOpen".into()], start: Some(20), end: Some(60) };
    let mut local = anim.frames.clone();
    // Sent with locks, then without (kept), then with none (cleared).
    for (seq, locks, locked) in [(1, Some(vec![lock])), (2, None), (3, Some(vec![]))].into_iter().zip([true, true, false]).map(|((s, l), k)| (s, l, k)) {
        let op = offset("lips_inner_vertical", 20, 60, 0.2 * seq as f32);
        client.send(&ClientMessage::Edit { seq, ops: vec![op], locks }).await?;
        computed(&mut client, &mut local, window).await?;
        let now = export(&mut client, 100 + seq).await?;
        assert_eq!(jaw_at(&now) == jaw_at(&anim), locked, "edit {seq}: jawOpen locked: {locked}");
    }
    client.close().await?;
    server.stop(Duration::from_secs(10)).await?;
    Ok(())
}
