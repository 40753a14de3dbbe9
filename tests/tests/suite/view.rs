//! The view of a run: `preshape-view`'s MCAP recording read back by an independent reader (the
//! `mcap` crate), its live scene read by a client written against Foxglove's WebSocket protocol
//! (v1: JSON `advertise`/`subscribe`, binary `messageData` frames), and `preshape-replay` on the
//! shipped recording of the paper's task.

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::messages::{Log, SceneUpdate};
use preshape_tests::{Daemon, default_config, start_daemons, unique_domain, wait_until, workspace_dir};

/// What a recording holds on one topic.
#[derive(Debug, Default)]
struct Topic {
    count: u64,
    schema_name: String,
    schema_encoding: String,
    message_encoding: String,
}

/// Every topic the view writes, with its schema name, schema encoding and message encoding.
fn expected_topics() -> BTreeMap<&'static str, (&'static str, &'static str, &'static str)> {
    let layout = ("x-preshape-layout", "x-preshape-repr-c");
    let mut t = BTreeMap::new();
    for (topic, schema) in [
        ("/wire/state/joints", "preshape::JointStates"),
        ("/wire/state/bases", "preshape::HandBasePoses"),
        ("/wire/state/objects", "preshape::ObjectPoses"),
        ("/wire/command", "preshape::Command"),
        ("/wire/status", "preshape::PlannerStatus"),
        ("/wire/heartbeat/bridge", "preshape::Heartbeat"),
        ("/wire/heartbeat/planner", "preshape::Heartbeat"),
    ] {
        t.insert(topic, (schema, layout.0, layout.1));
    }
    t.insert("/tf", ("foxglove.FrameTransforms", "protobuf", "protobuf"));
    t.insert("/scene", ("foxglove.SceneUpdate", "protobuf", "protobuf"));
    t.insert("/log", ("foxglove.Log", "protobuf", "protobuf"));
    for topic in ["/plot/distance", "/plot/joints", "/plot/planner"] {
        t.insert(topic, ("", "jsonschema", "json"));
    }
    t
}

/// `key=value` after `prefix` on the first line of `out` that holds `prefix`.
fn summary_value(out: &str, prefix: &str, key: &str) -> Option<String> {
    let line = out.lines().find_map(|l| l.split_once(prefix).map(|(_, rest)| rest))?;
    line.split_whitespace().find_map(|kv| kv.strip_prefix(&format!("{key}=")).map(str::to_owned))
}

/// `preshape-demo --task --record F` records the whole box opening; the `mcap` crate reads it
/// back: every topic is there with its schema, the wire topics hold exactly what the daemons say
/// they sent, the scene and the plots come at their rates over the run's span in state time, the
/// log tells the task's steps in order and the daemons' lives, and the configuration and the
/// metadata a replay needs are attached.
#[test]
fn the_recorded_task_demo_reads_back_with_every_topic_its_schema_and_its_counts() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = dir.path().join("task.mcap");
    let file_arg = file.to_str().expect("utf-8 path");
    let mut demo = Daemon::spawn("preshape-demo", &["--task", "--no-plots", "--timeout-s", "150", "--record", file_arg]);
    let status = demo.wait_timeout(Duration::from_secs(300)).expect("the recorded task demo finished");
    let out = demo.stdout();
    assert!(status.success(), "{status}\n{out}\n{}", demo.stderr());
    assert!(out.contains("demo done: the box is open"), "{out}");
    assert_eq!(summary_value(&out, "preshape-view summary:", "missed").as_deref(), Some("0"), "the view missed messages:\n{out}");

    let bytes = std::fs::read(&file).expect("the recording");
    let summary = mcap::Summary::read(&bytes).expect("an MCAP summary").expect("the recording has a summary section");
    let mut topics: BTreeMap<String, Topic> = BTreeMap::new();
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref();
        topics.insert(
            ch.topic.clone(),
            Topic {
                count: 0,
                schema_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                message_encoding: ch.message_encoding.clone(),
            },
        );
    }
    let (mut first_stamp, mut last_stamp) = (u64::MAX, 0u64);
    let mut logs = Vec::new();
    let mut last_scene = None;
    for m in mcap::MessageStream::new(&bytes).expect("a message stream") {
        let m = m.expect("a readable message");
        topics.get_mut(&m.channel.topic).expect("a message on a channel of the summary").count += 1;
        match m.channel.topic.as_str() {
            "/wire/state/joints" => {
                let js: preshape_interfaces::JointStates = preshape_view::wire::from_bytes(&m.data).expect("joint states of this layout");
                first_stamp = first_stamp.min(js.header.stamp_ns);
                last_stamp = last_stamp.max(js.header.stamp_ns);
            }
            "/log" => logs.push(Log::decode(&m.data[..]).expect("a foxglove.Log")),
            "/scene" => last_scene = Some(SceneUpdate::decode(&m.data[..]).expect("a foxglove.SceneUpdate")),
            _ => {}
        }
    }

    // Every topic, with its schema.
    let expected = expected_topics();
    assert_eq!(topics.keys().map(String::as_str).collect::<Vec<_>>(), expected.keys().copied().collect::<Vec<_>>());
    for (name, (schema, schema_enc, msg_enc)) in &expected {
        let t = &topics[*name];
        assert!(t.count > 0, "{name} holds no message");
        if !schema.is_empty() {
            assert_eq!(t.schema_name, *schema, "{name}");
        }
        assert_eq!((t.schema_encoding.as_str(), t.message_encoding.as_str()), (*schema_enc, *msg_enc), "{name}");
    }

    // The wire: exactly what the daemons sent.
    let planner_sent = |k: &str| summary_value(&out, "planner summary:", k).and_then(|v| v.parse::<u64>().ok());
    let bridge_sent = |k: &str| summary_value(&out, "bridge summary:", k).and_then(|v| v.parse::<u64>().ok());
    // The planner sends one command per tick; the bridge one state per cycle.
    assert_eq!(Some(topics["/wire/command"].count), planner_sent("ticks"), "commands recorded vs sent:\n{out}");
    assert_eq!(Some(topics["/wire/state/joints"].count), bridge_sent("cycles"), "states recorded vs sent:\n{out}");
    assert_eq!(topics["/wire/state/joints"].count, topics["/wire/state/objects"].count);
    assert_eq!(topics["/wire/state/joints"].count, topics["/wire/state/bases"].count);
    // The writer's own counts, as the view printed them, agree with the reader's.
    for (name, t) in &topics {
        assert_eq!(summary_value(&out, "preshape-view summary:", name).and_then(|v| v.parse().ok()), Some(t.count), "{name}:\n{out}");
    }

    // The scene and the plots at their rates (30 and 100 Hz) in state time.
    let span_s = (last_stamp - first_stamp) as f64 * 1e-9;
    assert!(span_s > 10.0, "the task ran {span_s} s");
    for (name, hz) in [("/scene", 30.0), ("/tf", 30.0), ("/plot/distance", 100.0), ("/plot/joints", 100.0), ("/plot/planner", 100.0)] {
        let n = topics[name].count as f64;
        assert!(n <= span_s * hz + 2.0 && n >= 0.85 * span_s * hz, "{name}: {n} messages over {span_s:.1} s at {hz} Hz");
    }

    // The log: the task's steps in order, and both daemons' lives.
    let lines: Vec<&str> = logs.iter().map(|l| l.message.as_str()).collect();
    let steps: Vec<u32> = lines.iter().filter_map(|l| l.strip_prefix("step ")?.split(':').next()?.parse().ok()).collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "steps out of order: {lines:?}");
    for n in 1..=5 {
        assert!(steps.contains(&n), "step {n} is not in the log: {lines:?}");
    }
    for who in ["bridge", "planner"] {
        for state in ["running", "stopping"] {
            assert!(lines.iter().any(|l| l.starts_with(who) && l.ends_with(state)), "no '{who} ... {state}' in {lines:?}");
        }
    }

    // The last scene: both hands with one cube per collision box, the box (with its opening area),
    // the table.
    let scene = last_scene.expect("a scene");
    let setup = preshape_config::Setup::load(default_config()).expect("the shipped configuration");
    let ids: Vec<&str> = scene.entities.iter().map(|e| e.id.as_str()).collect();
    for (h, id) in ["right/links", "left/links"].into_iter().enumerate() {
        let e = scene.entities.iter().find(|e| e.id == id).unwrap_or_else(|| panic!("no {id} in {ids:?}"));
        assert_eq!(e.cubes.len(), preshape_model::geometry::HandShapes::new(&setup.hands[h]).links.len(), "{id}");
    }
    let boxes = scene.entities.iter().find(|e| e.id == "box").expect("the box");
    assert_eq!(boxes.cubes.len(), 2, "the box and its opening area");
    assert!(ids.contains(&"table"), "{ids:?}");

    // What a replay needs: the configuration and the run's metadata.
    let meta_index = summary.metadata_indexes.iter().find(|m| m.name == "preshape").expect("the preshape metadata record");
    let meta = mcap::read::metadata(&bytes, meta_index).expect("the metadata");
    assert_eq!(meta.metadata.get("planner_mode").map(String::as_str), Some("task"));
    assert_eq!(meta.metadata.get("rate_hz").map(String::as_str), Some("1000"));
    let att_index = summary.attachment_indexes.iter().find(|a| a.name == "preshape.toml").expect("the configuration attached");
    let att = mcap::read::attachment(&bytes, att_index).expect("the attachment");
    let text = std::str::from_utf8(&att.data).expect("utf-8 configuration");
    text.parse::<toml::Table>().expect("the attached configuration is TOML");
}

/// One WebSocket frame of Foxglove's protocol.
enum Frame {
    Json(serde_json::Value),
    /// `messageData` (opcode 1): subscription id and payload.
    Message(u32, Vec<u8>),
}

fn read_frame(ws: &mut tungstenite::WebSocket<TcpStream>) -> Option<Frame> {
    match ws.read() {
        Ok(tungstenite::Message::Text(t)) => Some(Frame::Json(serde_json::from_str(t.as_str()).expect("a JSON server message"))),
        Ok(tungstenite::Message::Binary(b)) if b.len() >= 13 && b[0] == 1 => {
            Some(Frame::Message(u32::from_le_bytes([b[1], b[2], b[3], b[4]]), b[13..].to_vec()))
        }
        Ok(_) => None,
        Err(tungstenite::Error::Io(e)) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => None,
        Err(e) => panic!("reading from the view's WebSocket: {e}"),
    }
}

/// A client of Foxglove's WebSocket protocol connects to `preshape-view --serve` (on an address
/// the system picks) while the daemons run, subscribes to `/scene` from the server's
/// advertisement, and decodes scene updates holding both hands, the box and the table.
#[test]
fn a_foxglove_websocket_client_receives_the_scene_with_both_hands_the_box_and_the_table() {
    let domain = unique_domain("view-ws");
    let (_bridge, _planner) = start_daemons("preshape-bridge", &[], &domain, "event");
    let cfg = default_config();
    let mut view =
        Daemon::spawn("preshape-view", &["--config", cfg.to_str().expect("utf-8"), "--domain", &domain, "--serve", "127.0.0.1:0"]);
    let mut addr = None;
    assert!(
        wait_until(Duration::from_secs(30), || {
            addr = view.stdout().lines().find_map(|l| l.strip_prefix("preshape-view: serving ws://").map(str::to_owned));
            addr.is_some()
        }),
        "the view did not say where it serves:\n{}\n{}",
        view.stdout(),
        view.stderr()
    );
    let addr = addr.expect("an address");
    let stream = TcpStream::connect(&addr).expect("connecting to the view");
    stream.set_read_timeout(Some(Duration::from_millis(200))).expect("read timeout");
    let mut request = tungstenite::client::IntoClientRequest::into_client_request(format!("ws://{addr}")).expect("a request");
    request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().expect("a header value"));
    let (mut ws, response) = tungstenite::client(request, stream).expect("the WebSocket handshake");
    assert_eq!(response.headers().get("Sec-WebSocket-Protocol").and_then(|v| v.to_str().ok()), Some("foxglove.sdk.v1"));

    let setup = preshape_config::Setup::load(&cfg).expect("the shipped configuration");
    let links = [0, 1].map(|h| preshape_model::geometry::HandShapes::new(&setup.hands[h]).links.len());
    let (mut server_info, mut subscribed) = (false, false);
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut seen = None;
    while Instant::now() < deadline && seen.is_none() {
        match read_frame(&mut ws) {
            Some(Frame::Json(v)) if v["op"] == "serverInfo" => server_info = true,
            Some(Frame::Json(v)) if v["op"] == "advertise" && !subscribed => {
                let channels = v["channels"].as_array().expect("advertised channels");
                if let Some(c) = channels.iter().find(|c| c["topic"] == "/scene") {
                    assert_eq!(c["schemaName"], "foxglove.SceneUpdate");
                    assert_eq!(c["encoding"], "protobuf");
                    let id = c["id"].as_u64().expect("a channel id");
                    let sub = serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": id}]});
                    ws.send(tungstenite::Message::text(sub.to_string())).expect("subscribing");
                    subscribed = true;
                }
            }
            Some(Frame::Message(7, payload)) => {
                let scene = SceneUpdate::decode(&payload[..]).expect("a foxglove.SceneUpdate");
                let cubes = |id: &str| scene.entities.iter().find(|e| e.id == id).map(|e| e.cubes.len());
                if cubes("right/links") == Some(links[0])
                    && cubes("left/links") == Some(links[1])
                    && cubes("box").is_some()
                    && cubes("table").is_some()
                {
                    seen = Some(scene.entities.iter().map(|e| e.id.clone()).collect::<Vec<_>>());
                }
            }
            _ => {}
        }
    }
    assert!(server_info, "no serverInfo from the view");
    assert!(subscribed, "the view never advertised /scene");
    let ids = seen.unwrap_or_else(|| panic!("no scene with both hands, the box and the table:\n{}", view.stderr()));
    for id in ["camera", "obstacles"] {
        assert!(ids.iter().any(|e| e == id), "{id} missing from {ids:?}");
    }
    let _ = ws.close(None);
    let status = view.terminate();
    assert!(status.success(), "the view on SIGTERM: {status}\n{}", view.stderr());
    assert!(view.stdout().contains("preshape-view summary: missed=0"), "{}", view.stdout());
}

/// The shipped recording of the paper's task (`tests/fixtures/task-100hz.mcap`, see docs/view.md).
fn fixture() -> PathBuf {
    workspace_dir().join("tests/fixtures/task-100hz.mcap")
}

/// `preshape-replay` on the shipped recording exits 0: the planner of today answers its states
/// with the commands it recorded, step for step. With one gain changed it reports the divergence
/// (exit 1), naming the first command that differs.
#[test]
fn the_shipped_task_recording_replays_to_a_match_and_a_changed_gain_diverges() {
    let fixture = fixture();
    let f = fixture.to_str().expect("utf-8 path");
    let mut same = Daemon::spawn("preshape-replay", &[f]);
    let status = same.wait_timeout(Duration::from_secs(240)).expect("the replay finished");
    let out = same.stdout();
    assert_eq!(status.code(), Some(0), "{out}\n{}", same.stderr());
    assert!(out.contains("replay matches the recording"), "{out}");
    assert!(out.contains(" 0 commands beyond tolerance"), "{out}");

    let mut changed = Daemon::spawn("preshape-replay", &[f, "--set", "planner.field.k_joint=4.5"]);
    let status = changed.wait_timeout(Duration::from_secs(240)).expect("the changed replay finished");
    let out = changed.stdout();
    assert_eq!(status.code(), Some(1), "{out}\n{}", changed.stderr());
    assert!(out.contains("replay diverges from the recording"), "{out}");
    assert!(out.contains("first divergence: cycle "), "{out}");
}
