//! The HTTP API end to end: the real server on 127.0.0.1:0, in-process, driven with reqwest.

use reqwest::StatusCode;
use serde_json::{Value, json};
use std::time::Duration;
use swarmstep_server::hosting::Limits;
use swarmstep_server::{ServeConfig, run};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A server running in this process, stopped when dropped (or explicitly, to wait for it).
struct Server {
    base: String,
    http: reqwest::Client,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<std::io::Result<()>>>,
}

/// What a request answered.
struct Reply {
    status: StatusCode,
    body: Value,
}

impl Reply {
    /// The error object, checking the shape every error must have.
    fn error(&self) -> &Value {
        let e = &self.body["error"];
        assert!(
            e["code"].is_string() && e["message"].is_string(),
            "not an error body: {}",
            self.body
        );
        e
    }
    fn message(&self) -> &str {
        self.error()["message"].as_str().unwrap_or_default()
    }
    fn code(&self) -> &str {
        self.error()["code"].as_str().unwrap_or_default()
    }
}

async fn start() -> Server {
    start_with(ServeConfig::default()).await
}

async fn start_with(config: ServeConfig) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind 127.0.0.1:0");
    let addr = listener.local_addr().expect("local addr");
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(run(listener, config, async {
        let _ = stopped.await;
    }));
    let http = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    Server {
        base: format!("http://{addr}"),
        http,
        stop: Some(stop),
        task: Some(task),
    }
}

impl Server {
    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    async fn send(&self, req: reqwest::RequestBuilder) -> Reply {
        let res = req.send().await.expect("request");
        let status = res.status();
        let text = res.text().await.expect("body");
        let body = if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text).unwrap_or(Value::String(text))
        };
        Reply { status, body }
    }

    async fn get(&self, path: &str) -> Reply {
        self.send(self.http.get(self.url(path))).await
    }

    async fn post(&self, path: &str, body: Value) -> Reply {
        self.send(self.http.post(self.url(path)).json(&body)).await
    }

    async fn post_empty(&self, path: &str) -> Reply {
        self.send(self.http.post(self.url(path))).await
    }

    async fn delete(&self, path: &str) -> Reply {
        self.send(self.http.delete(self.url(path))).await
    }

    /// Create a session of `preset` with `seed`; returns its id.
    async fn create(&self, preset: &str, seed: u64) -> String {
        let r = self
            .post("/v1/sessions", json!({"preset": preset, "seed": seed}))
            .await;
        assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
        r.body["id"].as_str().expect("id").to_string()
    }

    async fn step(&self, id: &str, ticks: u64) -> Value {
        let r = self
            .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": ticks}))
            .await;
        assert_eq!(r.status, StatusCode::OK, "{}", r.body);
        r.body
    }

    /// Start a run of `id` until `until`; returns the accepted session.
    async fn run(&self, id: &str, until: Value) -> Value {
        let r = self
            .post(&format!("/v1/sessions/{id}/run"), json!({ "until": until }))
            .await;
        assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.body);
        r.body
    }

    /// Poll the session until it is no longer running.
    async fn wait_not_running(&self, id: &str) -> Value {
        loop {
            let r = self.get(&format!("/v1/sessions/{id}")).await;
            assert_eq!(r.status, StatusCode::OK, "{}", r.body);
            if r.body["status"] != "running" {
                return r.body;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// Stop the server as Ctrl-C would, and wait until it has finished.
    async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.expect("server task").expect("server result");
        }
    }
}

/// Guard against a hang: a test that waits on the server fails instead of blocking CI.
async fn within<T>(what: &str, f: impl std::future::Future<Output = T>) -> T {
    tokio::time::timeout(Duration::from_secs(60), f)
        .await
        .unwrap_or_else(|_| panic!("{what} did not finish"))
}

#[tokio::test(flavor = "multi_thread")]
async fn presets_are_listed_with_their_full_config() {
    let s = start().await;
    let r = s.get("/v1/presets").await;
    assert_eq!(r.status, StatusCode::OK);
    let names: Vec<&str> = r
        .body
        .as_array()
        .expect("list")
        .iter()
        .filter_map(|p| p["name"].as_str())
        .collect();
    assert!(names.contains(&"paper-sim1"), "{names:?}");
    let r = s.get("/v1/presets/paper-sim1").await;
    assert_eq!(r.status, StatusCode::OK);
    assert_eq!(r.body["robots"].as_array().map(Vec::len), Some(2));
    assert_eq!(r.body["chain"].as_array().map(Vec::len), Some(4));
    let r = s.get("/v1/presets/no-such").await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert!(
        r.message().contains("paper-sim1"),
        "should list the known presets: {}",
        r.message()
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn sessions_are_created_from_a_preset_or_a_config_and_bad_requests_say_why() {
    let s = start().await;
    let res = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"preset": "paper-sim1", "seed": 7}))
        .send()
        .await
        .expect("post");
    assert_eq!(res.status(), StatusCode::CREATED);
    let location = res
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let body: Value = res.json().await.expect("json");
    assert_eq!(
        location.as_deref(),
        Some(format!("/v1/sessions/{}", body["id"].as_str().unwrap_or("?")).as_str())
    );
    assert_eq!(body["status"], "paused");
    assert_eq!(body["tick"], 0);
    assert_eq!(body["rewards"], 0);
    assert_eq!(body["preset"], "paper-sim1");
    assert_eq!(body["seed"], 7);

    // A full config, copied from the preset and edited.
    let mut config = s.get("/v1/presets/paper-sim1").await.body;
    config["name"] = json!("my-arena");
    let r = s
        .post("/v1/sessions", json!({"config": config.clone()}))
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    assert_eq!(r.body["preset"], "my-arena");
    assert_eq!(
        r.body["seed"], config["seed"],
        "without a seed the config's own is used"
    );
    let listed = s.get("/v1/sessions").await.body;
    assert_eq!(listed.as_array().map(Vec::len), Some(2));

    // A config that is well-formed JSON but breaks a rule: 422 naming the field.
    let mut bad = config.clone();
    bad["body"] = json!({"radius": -1.0});
    let r = s.post("/v1/sessions", json!({"config": bad})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", r.body);
    assert!(
        r.message().contains("config.body.radius"),
        "{}",
        r.message()
    );
    assert_eq!(r.error()["field"], "config.body.radius");

    // A field of the wrong type: 422 naming its path.
    let mut bad = config.clone();
    bad["targets"][0]["x"] = json!("left");
    let r = s.post("/v1/sessions", json!({"config": bad})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", r.body);
    assert!(
        r.message().contains("config.targets[0].x"),
        "{}",
        r.message()
    );

    let r = s
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "config": config}),
        )
        .await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "both");
    assert!(r.message().contains("not both"), "{}", r.message());
    let r = s.post("/v1/sessions", json!({"seed": 3})).await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "neither");
    let r = s
        .post("/v1/sessions", json!({"preset": "paper-sim9"}))
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "preset");
    let r = s
        .post("/v1/sessions", json!({"preset": "paper-sim1", "sead": 3}))
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(r.message().contains("sead"), "{}", r.message());
}

#[tokio::test(flavor = "multi_thread")]
async fn step_advances_and_returns_the_events_of_those_ticks() {
    let s = start().await;
    let id = s.create("paper-sim1", 3).await;
    let out = s.step(&id, 60).await;
    assert_eq!(out["tick"], 60);
    assert_eq!(out["ticks"], 60);
    assert_eq!(out["session"]["status"], "paused");
    let events = out["events"].as_array().expect("events");
    assert!(
        !events.is_empty(),
        "60 ticks of paper-sim1 reach at least one target: {out}"
    );
    let seqs: Vec<u64> = events.iter().filter_map(|e| e["seq"].as_u64()).collect();
    assert_eq!(
        seqs,
        (1..=events.len() as u64).collect::<Vec<_>>(),
        "numbered from 1 in order"
    );
    assert!(
        events
            .iter()
            .all(|e| e["type"].is_string() && e["tick"].as_u64().is_some_and(|t| t < 60))
    );
    let out = s.step(&id, 7).await;
    assert_eq!(out["tick"], 67);
    assert_eq!(s.get(&format!("/v1/sessions/{id}")).await.body["tick"], 67);

    let r = s
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 0}))
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "ticks");
    let r = s
        .post(
            &format!("/v1/sessions/{id}/step"),
            json!({"ticks": 100_001}),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        r.message().contains("100000") && r.message().contains("/run"),
        "{}",
        r.message()
    );
    let r = s
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": -3}))
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(r.message().contains("ticks"), "{}", r.message());
}

#[tokio::test(flavor = "multi_thread")]
async fn run_until_rewards_finishes_and_only_a_condition_that_holds_is_refused() {
    let s = start().await;
    let id = s.create("paper-sim1", 1).await;
    let accepted = s.run(&id, json!({"rewards": 3})).await;
    assert_eq!(accepted["until"], json!({"rewards": 3}));
    let done = within("run to 3 rewards", s.wait_not_running(&id)).await;
    assert_eq!(done["status"], "finished", "{done}");
    assert_eq!(done["stopped_by"], json!({"rewards": 3}));
    assert_eq!(done["rewards"], 3);
    assert!(
        done["reason"]
            .as_str()
            .is_some_and(|r| r.contains("3 rewards")),
        "{done}"
    );

    // Running it again to a condition that holds is refused; going on is not.
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"rewards": 3}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CONFLICT, "{}", r.body);
    assert_eq!(r.code(), "wrong_state");
    assert!(
        r.message().contains("already reached") && r.message().contains("reset"),
        "{}",
        r.message()
    );
    let r = s.post_empty(&format!("/v1/sessions/{id}/pause")).await;
    assert_eq!(
        r.status,
        StatusCode::CONFLICT,
        "a finished session is not running"
    );
    let r = s
        .post(
            &format!("/v1/sessions/{id}/signals"),
            json!({"value": -1.0}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    let out = s.step(&id, 2).await;
    assert_eq!(out["tick"].as_u64(), done["tick"].as_u64().map(|t| t + 2));
    assert_eq!(out["session"]["status"], "paused");

    let r = s.post_empty(&format!("/v1/sessions/{id}/reset")).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.body);
    assert_eq!(r.body["status"], "paused");
    assert_eq!(r.body["tick"], 0);
    assert_eq!(r.body["rewards"], 0);

    // Ticks mean total ticks; a condition that already holds is refused.
    s.step(&id, 10).await;
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 10}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CONFLICT, "{}", r.body);
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 25}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.body);
    let done = within("run to tick 25", s.wait_not_running(&id)).await;
    assert_eq!(done["tick"], 25);
    assert_eq!(done["stopped_by"], json!({"ticks": 25}));
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": "sometime"}),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(r.message().contains("until"), "{}", r.message());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_running_session_can_be_paused_and_refuses_steps_and_resets_meanwhile() {
    let s = start().await;
    let id = s.create("paper-sim1", 2).await;
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"rewards": 100000}, "max_ticks": 1_000_000}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED, "{}", r.body);
    assert_eq!(r.body["status"], "running");

    let r = s
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 1}))
        .await;
    assert_eq!(
        r.status,
        StatusCode::CONFLICT,
        "step while running: {}",
        r.body
    );
    assert!(r.message().contains("pause"), "{}", r.message());
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"rewards": 1}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CONFLICT, "run while running");
    let r = s.post_empty(&format!("/v1/sessions/{id}/reset")).await;
    assert_eq!(r.status, StatusCode::CONFLICT, "reset while running");
    // Signals are welcome while it runs.
    let r = s
        .post(&format!("/v1/sessions/{id}/signals"), json!({"value": 0.5}))
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);

    let r = s.post_empty(&format!("/v1/sessions/{id}/pause")).await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.body);
    assert_eq!(r.body["status"], "paused");
    let at = r.body["tick"].as_u64().expect("tick");
    let again = s.get(&format!("/v1/sessions/{id}")).await.body;
    assert_eq!(again["status"], "paused");
    assert_eq!(again["tick"], at, "a paused session does not advance");
    let r = s.post_empty(&format!("/v1/sessions/{id}/pause")).await;
    assert_eq!(
        r.status,
        StatusCode::CONFLICT,
        "pausing a paused session is not a silent no-op"
    );
    // It goes on from where it stopped.
    let out = s.step(&id, 3).await;
    assert_eq!(out["tick"].as_u64(), Some(at + 3));
}

#[tokio::test(flavor = "multi_thread")]
async fn signals_are_scheduled_recorded_and_delivered_and_bad_ones_name_the_field() {
    let s = start().await;
    let id = s.create("paper-sim1", 4).await;
    s.step(&id, 5).await;
    let path = format!("/v1/sessions/{id}/signals");
    let r = s.post(&path, json!({"value": -1.0})).await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    assert_eq!(
        r.body,
        json!({"tick": 5, "value": -1.0, "robots": []}),
        "default: next tick, every robot"
    );
    let r = s
        .post(
            &path,
            json!({"value": 0.25, "robots": ["r2"], "at_tick": 9}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    assert_eq!(r.body, json!({"tick": 9, "value": 0.25, "robots": ["r2"]}));

    let r = s.post(&path, json!({"value": 2.0})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "value");
    assert!(r.message().starts_with("value:"), "{}", r.message());
    let r = s.post(&path, json!({"value": "lots"})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(r.message().contains("value"), "{}", r.message());
    let r = s.post(&path, json!({"value": 1.0, "at_tick": 2})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "at_tick");
    let r = s.post(&path, json!({"value": 1.0, "robots": ["r7"]})).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "robots");

    let log = s.get(&path).await;
    assert_eq!(log.status, StatusCode::OK);
    assert_eq!(
        log.body,
        json!([{"tick": 5, "value": -1.0, "robots": []}, {"tick": 9, "value": 0.25, "robots": ["r2"]}])
    );
    let out = s.step(&id, 10).await;
    let delivered: Vec<&Value> = out["events"]
        .as_array()
        .expect("events")
        .iter()
        .filter(|e| e["type"] == "signal")
        .collect();
    assert_eq!(delivered.len(), 2, "{out}");
    assert_eq!(delivered[0]["tick"], 5);
    assert_eq!(delivered[1]["robots"], json!(["r2"]));
    assert_eq!(out["session"]["signals"], 2);
}

#[tokio::test(flavor = "multi_thread")]
async fn neurons_can_be_listed_filtered_and_read_one_by_one_with_a_trace() {
    let s = start().await;
    let id = s.create("paper-sim1", 5).await;
    s.step(&id, 3).await;
    let base = format!("/v1/sessions/{id}/robots/r1");
    let all = s.get(&format!("{base}/neurons")).await;
    assert_eq!(all.status, StatusCode::OK, "{}", all.body);
    let neurons = all.body["neurons"].as_array().expect("neurons");
    assert!(neurons.len() > 10, "{}", all.body);
    for key in [
        "name",
        "role",
        "v",
        "u",
        "bias",
        "input",
        "spikes_last_step",
        "spikes_total",
    ] {
        assert!(
            neurons.iter().all(|n| n.get(key).is_some()),
            "a neuron lacks {key}"
        );
    }
    assert_eq!(
        all.body["bias"].as_object().map(|b| b.len()),
        Some(4),
        "one bias per colour"
    );

    let some = s
        .get(&format!("{base}/neurons?module=blue&role=vision"))
        .await;
    assert_eq!(some.status, StatusCode::OK, "{}", some.body);
    let some = some.body["neurons"].as_array().expect("neurons").clone();
    assert!(!some.is_empty() && some.len() < neurons.len());
    assert!(
        some.iter()
            .all(|n| n["module"] == "blue" && n["role"] == "vision"),
        "{some:?}"
    );

    let r = s.get(&format!("{base}/neurons?module=teal")).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(r.error()["field"], "module");
    let r = s.get(&format!("{base}/neurons?role=poet")).await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(
        r.message().contains("vision"),
        "lists the roles: {}",
        r.message()
    );
    let r = s.get(&format!("{base}/neurons?colour=blue")).await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "unknown query parameter");
    assert!(r.message().contains("colour"), "{}", r.message());

    let name = some[0]["name"].as_str().expect("name");
    let one = s.get(&format!("{base}/neurons/{name}")).await;
    assert_eq!(one.status, StatusCode::OK, "{}", one.body);
    assert_eq!(one.body["name"], name);
    assert!(
        one.body["trace"].as_array().is_some_and(|t| !t.is_empty()),
        "one neuron carries its trace: {}",
        one.body
    );
    assert!(
        neurons.iter().all(|n| n.get("trace").is_none()),
        "the list does not"
    );

    let r = s.get(&format!("{base}/neurons/NoSuchNeuron")).await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert!(
        r.message().contains(name),
        "lists the neurons: {}",
        r.message()
    );
    let r = s.get(&format!("/v1/sessions/{id}/robots/r9/neurons")).await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert!(r.message().contains("r1"), "{}", r.message());

    let syn = s.get(&format!("{base}/synapses")).await;
    assert_eq!(syn.status, StatusCode::OK);
    let syn = syn.body["synapses"].as_array().expect("synapses").clone();
    assert!(!syn.is_empty());
    assert!(
        syn.iter()
            .all(|x| x["pre"].is_string() && x["post"].is_string() && x["weight"].is_number())
    );
}

/// While a session runs, its world and its neuron and synapse lists are answered from what the
/// session's thread publishes after each tick, without waiting for the thread: every answer must
/// be exactly the state of a twin session stepped to the tick the answer stands at (its neurons
/// read one at a time, which always asks the twin's thread).
#[tokio::test(flavor = "multi_thread")]
async fn a_running_session_answers_world_and_neuron_queries_with_the_state_of_their_tick() {
    let s = start().await;
    let id = s.create("paper-sim1", 11).await;
    s.run(&id, json!({"ticks": 600})).await;
    let base = format!("/v1/sessions/{id}/robots/r1");
    let mut seen: std::collections::BTreeMap<u64, Value> = Default::default();
    let mut worlds: std::collections::BTreeMap<u64, Value> = Default::default();
    let mut synapse_ticks = 0;
    let session_tick = async || {
        s.get(&format!("/v1/sessions/{id}")).await.body["tick"]
            .as_u64()
            .expect("tick")
    };
    while seen.len() < 40 {
        let before = session_tick().await;
        let n = s.get(&format!("{base}/neurons")).await;
        let after = session_tick().await;
        assert_eq!(n.status, StatusCode::OK, "{}", n.body);
        // `tick` is the last frame the brain processed: the session stands one tick later.
        let tick = n.body["tick"].as_u64().map_or(0, |t| t + 1);
        assert!(
            (before..=after).contains(&tick),
            "an answer is the state between the request and its answer: {before} ≤ {tick} ≤ {after}"
        );
        seen.insert(tick, n.body);
        let before = session_tick().await;
        let w = s.get(&format!("/v1/sessions/{id}/world")).await;
        let after = session_tick().await;
        assert_eq!(w.status, StatusCode::OK, "{}", w.body);
        let tick = w.body["tick"].as_u64().expect("tick");
        assert!(
            (before..=after).contains(&tick),
            "{before} ≤ {tick} ≤ {after}"
        );
        worlds.insert(tick, w.body);
        let syn = s.get(&format!("{base}/synapses")).await;
        assert_eq!(syn.status, StatusCode::OK, "{}", syn.body);
        assert!(
            syn.body["synapses"]
                .as_array()
                .is_some_and(|a| !a.is_empty())
        );
        synapse_ticks += 1;
        if s.get(&format!("/v1/sessions/{id}")).await.body["status"] != "running" {
            break;
        }
    }
    assert!(synapse_ticks > 0);
    assert!(
        seen.len() >= 3,
        "too few distinct ticks answered: {:?}",
        seen.keys()
    );

    let twin = s.create("paper-sim1", 11).await;
    let spread = |m: &std::collections::BTreeMap<u64, Value>| -> Vec<u64> {
        let ticks: Vec<u64> = m.keys().copied().collect();
        (0..4).map(|k| ticks[k * (ticks.len() - 1) / 3]).collect()
    };
    let picks: std::collections::BTreeSet<u64> =
        spread(&seen).into_iter().chain(spread(&worlds)).collect();
    let mut at = 0;
    for tick in picks {
        if tick > at {
            s.step(&twin, tick - at).await;
            at = tick;
        }
        if let Some(world) = worlds.get(&tick) {
            let twin_world = s.get(&format!("/v1/sessions/{twin}/world")).await.body;
            assert_eq!(world, &twin_world, "the world at tick {tick}");
            // The robot views always ask the twin's thread.
            let views = s.get(&format!("/v1/sessions/{twin}/robots")).await.body;
            let views = views.as_array().expect("robot views");
            let robots = world["robots"].as_array().expect("robots");
            assert_eq!(views.len(), robots.len());
            for (view, pose) in views.iter().zip(robots) {
                for key in ["id", "x", "y", "heading", "left", "right"] {
                    assert_eq!(view[key], pose[key], "{key} at tick {tick}: {view} {pose}");
                }
            }
        }
        let Some(answer) = seen.get(&tick) else {
            continue;
        };
        assert_eq!(answer["robot"], "r1");
        for n in answer["neurons"].as_array().expect("neurons") {
            let name = n["name"].as_str().expect("name");
            let one = s
                .get(&format!("/v1/sessions/{twin}/robots/r1/neurons/{name}"))
                .await;
            assert_eq!(one.status, StatusCode::OK, "{}", one.body);
            // The one-neuron answer adds the trace; the rest must be the same bits.
            let mut one = one.body;
            for key in ["trace", "trace_dt_ms"] {
                one.as_object_mut().expect("object").remove(key);
            }
            let listed = n.clone();
            assert_eq!(
                listed, one,
                "neuron {name} as the running session answered at tick {tick}, against its twin"
            );
        }
        let twin_bias = s
            .get(&format!("/v1/sessions/{twin}/robots/r1/neurons"))
            .await
            .body["bias"]
            .clone();
        assert_eq!(answer["bias"], twin_bias, "bias at tick {tick}");
    }
    s.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn world_robots_summary_history_events_and_exports_describe_the_session() {
    let s = start().await;
    let id = s.create("paper-sim1", 1).await;
    let r = s
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"rewards": 2}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let done = within("run to 2 rewards", s.wait_not_running(&id)).await;
    let tick = done["tick"].as_u64().expect("tick");

    let world = s.get(&format!("/v1/sessions/{id}/world")).await.body;
    assert_eq!(world["tick"].as_u64(), Some(tick));
    assert_eq!(world["robots"].as_array().map(Vec::len), Some(2));
    let targets = world["targets"].as_array().expect("targets");
    assert_eq!(
        targets.iter().filter(|t| t["active"] == true).count(),
        1,
        "{world}"
    );
    assert!(world["robots"][0]["left"].is_number() && world["robots"][0]["heading"].is_number());

    let robots = s.get(&format!("/v1/sessions/{id}/robots")).await.body;
    assert_eq!(robots[0]["id"], "r1");
    assert_eq!(robots[0]["bias"].as_object().map(|b| b.len()), Some(4));
    assert!(robots[0]["active_colours"].is_array());
    let r2 = s.get(&format!("/v1/sessions/{id}/robots/r2")).await;
    assert_eq!(r2.body["id"], "r2");
    assert_eq!(
        s.get(&format!("/v1/sessions/{id}/robots/r3")).await.status,
        StatusCode::NOT_FOUND
    );

    let summary = s.get(&format!("/v1/sessions/{id}/summary")).await.body;
    assert_eq!(summary["rewards"], 2);
    assert_eq!(summary["ticks"].as_u64(), Some(tick));
    assert_eq!(summary["state_hash"].as_str().map(str::len), Some(64));
    assert_eq!(summary["preset"], "paper-sim1");

    let history = s.get(&format!("/v1/sessions/{id}/history")).await.body;
    let rewards = history["rewards"].as_array().expect("rewards");
    assert_eq!(rewards.len(), 2, "{history}");
    assert_eq!(rewards[0]["index"], 1);
    assert!(rewards[0]["bias"]["r1"]["blue"].is_number());
    assert_eq!(history["cycle_lengths"].as_array().map(Vec::len), Some(2));
    let reached: u64 = history["targets_reached"]["r1"]
        .as_object()
        .expect("r1")
        .values()
        .filter_map(Value::as_u64)
        .sum::<u64>()
        + history["targets_reached"]["r2"]
            .as_object()
            .expect("r2")
            .values()
            .filter_map(Value::as_u64)
            .sum::<u64>();
    assert_eq!(
        reached as usize,
        history["reaches"].as_array().map_or(0, Vec::len)
    );
    assert!(reached >= 8, "two chains of four targets: {history}");

    let events = s.get(&format!("/v1/sessions/{id}/events")).await.body;
    let all = events["events"].as_array().expect("events");
    assert_eq!(
        events["last_seq"].as_u64(),
        all.last().and_then(|e| e["seq"].as_u64())
    );
    assert_eq!(all.iter().filter(|e| e["type"] == "reward").count(), 2);
    let later = s
        .get(&format!("/v1/sessions/{id}/events?since=3&limit=2"))
        .await
        .body;
    let seqs: Vec<u64> = later["events"]
        .as_array()
        .expect("events")
        .iter()
        .filter_map(|e| e["seq"].as_u64())
        .collect();
    assert_eq!(seqs, vec![4, 5]);

    let files = s.get(&format!("/v1/sessions/{id}/export")).await.body;
    let names: Vec<&str> = files
        .as_array()
        .expect("files")
        .iter()
        .filter_map(|f| f["file"].as_str())
        .collect();
    for f in [
        "bias.csv",
        "targets.csv",
        "cycles.csv",
        "summary.json",
        "bias.svg",
        "manifest.json",
    ] {
        assert!(names.contains(&f), "{f} missing from {names:?}");
    }
    let res = s
        .http
        .get(s.url(&format!("/v1/sessions/{id}/export/bias.csv")))
        .send()
        .await
        .expect("get");
    assert_eq!(res.status(), StatusCode::OK);
    assert!(
        res.headers()["content-type"]
            .to_str()
            .is_ok_and(|c| c.starts_with("text/csv"))
    );
    let csv = res.text().await.expect("text");
    assert!(csv.starts_with("reward,tick,robot,colour,bias\n"), "{csv}");
    assert_eq!(
        csv.lines().count(),
        1 + 2 * 2 * 4,
        "header + rewards x robots x colours"
    );
    let exported = s
        .get(&format!("/v1/sessions/{id}/export/summary.json"))
        .await
        .body;
    assert_eq!(exported, summary, "the exported summary is the summary");
    let svg = s.get(&format!("/v1/sessions/{id}/export/bias.svg")).await;
    assert!(svg.body.as_str().is_some_and(|t| t.contains("<svg")));
    let r = s
        .get(&format!("/v1/sessions/{id}/export/secrets.txt"))
        .await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert!(r.message().contains("bias.csv"), "{}", r.message());
}

/// Read an SSE response until `done` holds over what arrived, or the stream ends.
async fn read_sse(res: &mut reqwest::Response, done: impl Fn(&str) -> bool) -> (String, bool) {
    let mut text = String::new();
    loop {
        if done(&text) {
            return (text, true);
        }
        match res.chunk().await.expect("chunk") {
            Some(bytes) => text.push_str(&String::from_utf8_lossy(&bytes)),
            None => return (text, false),
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_live_stream_delivers_numbered_events_and_tick_frames_and_ends_on_shutdown() {
    let s = start().await;
    let id = s.create("paper-sim1", 3).await;
    let mut res = s
        .http
        .get(s.url(&format!("/v1/sessions/{id}/stream")))
        .send()
        .await
        .expect("stream");
    assert_eq!(res.status(), StatusCode::OK);
    assert!(
        res.headers()["content-type"]
            .to_str()
            .is_ok_and(|c| c.starts_with("text/event-stream"))
    );
    // On connect: the status and a frame, so a page can draw at once.
    let (head, _) = within(
        "first frame",
        read_sse(&mut res, |t| t.contains("event: tick")),
    )
    .await;
    assert!(head.contains("event: status"), "{head}");

    let stepped = s.step(&id, 60).await;
    let n = stepped["events"].as_array().map_or(0, Vec::len);
    assert!(n > 0);
    let last = format!("id: {n}\n");
    let (text, _) = within(
        "the step's events",
        read_sse(&mut res, |t| t.contains(&last)),
    )
    .await;
    let frames: Vec<Value> = text
        .split("\n\n")
        .filter(|m| m.contains("event: event"))
        .filter_map(|m| m.lines().find_map(|l| l.strip_prefix("data: ")))
        .filter_map(|d| serde_json::from_str(d).ok())
        .collect();
    assert_eq!(frames.len(), n, "every event of the step, once: {text}");
    assert_eq!(
        frames,
        stepped["events"].as_array().cloned().unwrap_or_default()
    );
    assert!(
        text.contains("event: tick"),
        "a frame when the step ended: {text}"
    );

    // Resuming from a sequence number replays what followed it.
    let mut again = s
        .http
        .get(s.url(&format!("/v1/sessions/{id}/stream")))
        .header("Last-Event-ID", "1")
        .send()
        .await
        .expect("stream");
    let (replay, _) = within("the replay", read_sse(&mut again, |t| t.contains(&last))).await;
    assert!(
        !replay.contains("id: 1\n") && replay.contains("id: 2\n"),
        "{replay}"
    );

    // Shutdown ends every open stream, and the server then stops.
    let stop = tokio::spawn(s.shutdown());
    let (_, still_open) = within("stream end", read_sse(&mut res, |_| false)).await;
    assert!(!still_open);
    within("shutdown", stop).await.expect("shutdown task");
}

#[tokio::test(flavor = "multi_thread")]
async fn errors_have_one_shape_and_the_right_status() {
    let s = start().await;
    let id = s.create("paper-sim1", 1).await;

    for path in [
        "/v1/sessions/s999",
        "/v1/sessions/nope/world",
        "/v1/sessions/s999/summary",
        "/v1/sessions/s999/stream",
    ] {
        let r = s.get(path).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND, "{path}");
        assert_eq!(r.code(), "not_found");
    }
    let r = s.post("/v1/sessions/s999/step", json!({"ticks": 1})).await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    let r = s.get("/v2/everything").await;
    assert_eq!(r.status, StatusCode::NOT_FOUND);
    assert!(r.message().contains("/openapi.json"), "{}", r.message());
    let r = s.send(s.http.put(s.url("/v1/presets"))).await;
    assert_eq!(r.status, StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(r.code(), "method_not_allowed");

    let step = s.url(&format!("/v1/sessions/{id}/step"));
    let r = s
        .send(
            s.http
                .post(&step)
                .header("content-type", "application/json")
                .body("{\"ticks\": 3"),
        )
        .await;
    assert_eq!(r.status, StatusCode::BAD_REQUEST, "malformed JSON");
    assert_eq!(r.code(), "invalid_json");
    let r = s
        .send(
            s.http
                .post(&step)
                .header("content-type", "text/plain")
                .body("{\"ticks\": 3}"),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNSUPPORTED_MEDIA_TYPE);
    assert!(r.message().contains("application/json"), "{}", r.message());
    let r = s.send(s.http.post(&step).body("{\"ticks\": 3}")).await;
    assert_eq!(
        r.status,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "no content type"
    );
    let r = s
        .post(&format!("/v1/sessions/{id}/step"), json!({"tics": 3}))
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
    assert!(r.message().contains("tics"), "{}", r.message());

    // A body is an object: an array (which serde would read as the fields in order) or a
    // scalar is 422 naming the body, and nothing is applied.
    let before = s.get("/v1/sessions").await.body;
    for (path, body) in [
        (format!("/v1/sessions/{id}/reset"), json!([7])),
        (format!("/v1/sessions/{id}/reset"), json!([])),
        (format!("/v1/sessions/{id}/step"), json!([5])),
        (format!("/v1/sessions/{id}/step"), json!(5)),
        (format!("/v1/sessions/{id}/signals"), json!([-1])),
        (
            format!("/v1/sessions/{id}/run"),
            json!("division_of_labour"),
        ),
        ("/v1/sessions".to_string(), json!(["paper-sim1"])),
        ("/v1/sessions".to_string(), json!(null)),
    ] {
        let r = s.post(&path, body.clone()).await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{path} {body}");
        assert_eq!(r.error()["field"], "body", "{path} {body}: {}", r.body);
        assert!(r.message().contains("JSON object"), "{}", r.message());
    }
    // `config` and `preset` may be left out, never `null`; integers may be written as floats.
    let r = s
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "config": null}),
        )
        .await;
    assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{}", r.body);
    assert_eq!(r.error()["field"], "config", "{}", r.body);
    assert_eq!(s.get("/v1/sessions").await.body, before, "nothing changed");
    let r = s.get(&format!("/v1/sessions/{id}/signals")).await;
    assert_eq!(r.body, json!([]), "no signal");
    // `null` is the optional reset body left out.
    let r = s
        .post(&format!("/v1/sessions/{id}/reset"), json!(null))
        .await;
    assert_eq!(r.status, StatusCode::OK, "{}", r.body);
    assert_eq!(r.body["seed"], 1, "{}", r.body);
    assert_eq!(
        s.get(&format!("/v1/sessions/{id}")).await.body["tick"],
        0,
        "nothing was stepped"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn sessions_are_limited_and_can_be_deleted() {
    let limits = Limits {
        max_sessions: 2,
        ..Limits::default()
    };
    let s = start_with(ServeConfig {
        limits,
        ..ServeConfig::default()
    })
    .await;
    let a = s.create("paper-sim1", 1).await;
    let _b = s.create("paper-sim1", 2).await;
    let r = s
        .post("/v1/sessions", json!({"preset": "paper-sim1"}))
        .await;
    assert_eq!(r.status, StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(r.code(), "too_many_sessions");
    assert!(r.message().contains("DELETE"), "{}", r.message());

    // Deleting a running session stops it.
    let r = s
        .post(
            &format!("/v1/sessions/{a}/run"),
            json!({"until": {"rewards": 1000}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let r = s.delete(&format!("/v1/sessions/{a}")).await;
    assert_eq!(r.status, StatusCode::NO_CONTENT);
    assert_eq!(
        s.get(&format!("/v1/sessions/{a}")).await.status,
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        s.delete(&format!("/v1/sessions/{a}")).await.status,
        StatusCode::NOT_FOUND
    );
    let c = s.create("paper-sim1", 3).await;
    assert_ne!(c, a, "ids are not reused");
    let health = s.get("/healthz").await.body;
    assert_eq!(health["status"], "ok");
    assert_eq!(health["sessions"], 2);
}

#[tokio::test(flavor = "multi_thread")]
async fn one_session_runs_while_another_is_stepped_and_queried() {
    let s = start().await;
    let busy = s.create("paper-sim1", 8).await;
    let calm = s.create("paper-sim1", 9).await;
    let r = s
        .post(
            &format!("/v1/sessions/{busy}/run"),
            json!({"until": {"rewards": 100000}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    let out = s.step(&calm, 20).await;
    assert_eq!(out["tick"], 20);
    // The running session answers between its ticks.
    let world = s.get(&format!("/v1/sessions/{busy}/world")).await;
    assert_eq!(world.status, StatusCode::OK);
    assert_eq!(
        s.get(&format!("/v1/sessions/{busy}")).await.body["status"],
        "running"
    );
    assert_eq!(
        s.post_empty(&format!("/v1/sessions/{busy}/pause"))
            .await
            .status,
        StatusCode::OK
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn shutdown_interrupts_a_step_and_writes_each_sessions_ground_state() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = ServeConfig {
        data_dir: Some(dir.path().to_path_buf()),
        ..ServeConfig::default()
    };
    let s = start_with(config).await;
    let id = s.create("paper-sim1", 6).await;
    s.step(&id, 20).await;
    let r = s
        .post(
            &format!("/v1/sessions/{id}/signals"),
            json!({"value": -0.5, "robots": ["r1"], "at_tick": 30}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CREATED);
    let summary = s.get(&format!("/v1/sessions/{id}/summary")).await.body;
    let other = s.create("paper-sim1", 7).await;

    // A long step in flight answers with what it did.
    let step = {
        let http = s.http.clone();
        let url = s.url(&format!("/v1/sessions/{other}/step"));
        tokio::spawn(async move { http.post(url).json(&json!({"ticks": 100000})).send().await })
    };
    while s.get(&format!("/v1/sessions/{other}")).await.body["status"] != "running" {
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    within("shutdown", s.shutdown()).await;
    let res = within("step reply", step)
        .await
        .expect("task")
        .expect("step reply");
    assert_eq!(res.status(), StatusCode::OK);
    let out: Value = res.json().await.expect("json");
    assert_eq!(out["interrupted"], "shutdown", "{out}");
    assert!(out["ticks"].as_u64().is_some_and(|t| t < 100000));

    let files = dir.path().join("sessions").join(&id);
    let read = |name: &str| -> Value {
        let text =
            std::fs::read_to_string(files.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    assert_eq!(read("summary.json"), summary);
    assert_eq!(
        read("signals.json"),
        json!([{"tick": 30, "value": -0.5, "robots": ["r1"]}])
    );
    let session = read("session.json");
    assert_eq!(session["tick"], 20);
    assert_eq!(session["seed"], 6);
    assert_eq!(read("config.json")["name"], "paper-sim1");
    assert!(
        dir.path()
            .join("sessions")
            .join(&other)
            .join("summary.json")
            .exists()
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn the_openapi_document_lists_every_route() {
    let s = start().await;
    let doc = s.get("/openapi.json").await;
    assert_eq!(doc.status, StatusCode::OK);
    let paths = doc.body["paths"].as_object().expect("paths");
    let expected = [
        ("get", "/healthz"),
        ("get", "/v1/server"),
        ("get", "/openapi.json"),
        ("get", "/metrics"),
        ("get", "/v1/presets"),
        ("get", "/v1/presets/{name}"),
        ("get", "/v1/sessions"),
        ("post", "/v1/sessions"),
        ("get", "/v1/sessions/{id}"),
        ("delete", "/v1/sessions/{id}"),
        ("patch", "/v1/sessions/{id}"),
        ("post", "/v1/sessions/{id}/step"),
        ("post", "/v1/sessions/{id}/run"),
        ("post", "/v1/sessions/{id}/pause"),
        ("post", "/v1/sessions/{id}/reset"),
        ("get", "/v1/sessions/{id}/signals"),
        ("post", "/v1/sessions/{id}/signals"),
        ("get", "/v1/sessions/{id}/config"),
        ("get", "/v1/sessions/{id}/world"),
        ("get", "/v1/sessions/{id}/robots"),
        ("get", "/v1/sessions/{id}/robots/{robot}"),
        ("get", "/v1/sessions/{id}/robots/{robot}/neurons"),
        ("get", "/v1/sessions/{id}/robots/{robot}/neurons/{name}"),
        ("get", "/v1/sessions/{id}/robots/{robot}/synapses"),
        ("get", "/v1/sessions/{id}/summary"),
        ("get", "/v1/sessions/{id}/history"),
        ("get", "/v1/sessions/{id}/events"),
        ("get", "/v1/sessions/{id}/export"),
        ("get", "/v1/sessions/{id}/export/{file}"),
        ("get", "/v1/sessions/{id}/stream"),
        ("get", "/"),
        ("get", "/web/{file}"),
    ];
    for (method, path) in expected {
        assert!(
            paths.get(path).and_then(|p| p.get(method)).is_some(),
            "{method} {path} missing from /openapi.json"
        );
    }
    let documented: usize = paths
        .values()
        .filter_map(Value::as_object)
        .map(|p| p.len())
        .sum();
    assert_eq!(
        documented,
        expected.len(),
        "a documented route this test does not know: {:?}",
        paths.keys()
    );
    // Every documented route is served: none answers with the router's own 404/405.
    for (method, path) in expected {
        let concrete = path
            .replace("{id}", "s1")
            .replace("{robot}", "r1")
            .replace("{name}", "x")
            .replace("{file}", "x");
        let req = match method {
            "get" => s.http.get(s.url(&concrete)),
            "post" => s.http.post(s.url(&concrete)),
            _ => s.http.delete(s.url(&concrete)),
        };
        let r = s.send(req).await;
        if r.status == StatusCode::NOT_FOUND || r.status == StatusCode::METHOD_NOT_ALLOWED {
            assert!(
                !r.message().contains("no route") && r.code() != "method_not_allowed",
                "{method} {path}: {}",
                r.body
            );
        }
    }
}

/// The equivalence the lockstep design promises: the same ground state ends in the same state,
/// whether stepped over HTTP in uneven chunks, free-run in the background, or run by the CLI.
#[tokio::test(flavor = "multi_thread")]
async fn a_session_stepped_over_http_matches_the_cli_and_a_free_run() {
    const SEED: u64 = 11;
    const TICKS: u64 = 240;
    let s = start().await;
    // A run without signals, free-running: where the signals must make a difference.
    let plain = s.create("paper-sim1", SEED).await;
    let r = s
        .post(
            &format!("/v1/sessions/{plain}/run"),
            json!({"until": {"ticks": TICKS}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    within("run without signals", s.wait_not_running(&plain)).await;
    // A signal counts only for a module whose target was just touched: punish the first robot
    // to reach a target, at the next tick.
    let events = s.get(&format!("/v1/sessions/{plain}/events")).await.body;
    let first = events["events"]
        .as_array()
        .and_then(|e| {
            e.iter()
                .find(|e| e["type"] == "target_reached" && e["tick"].as_u64() > Some(10))
        })
        .cloned()
        .expect("a target reached");
    let (punished, at) = (
        first["robot"].clone(),
        first["tick"].as_u64().map(|t| t + 1),
    );

    let id = s.create("paper-sim1", SEED).await;
    let signals = format!("/v1/sessions/{id}/signals");
    let r = s
        .post(
            &signals,
            json!({"value": -1.0, "robots": [punished], "at_tick": at}),
        )
        .await;
    assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
    let mut tick = 0;
    for (i, chunk) in [7, 50, 13, 31, 1, 98, 40].into_iter().enumerate() {
        if i == 3 {
            // At the next tick, wherever the session is.
            let r = s.post(&signals, json!({"value": 0.6})).await;
            assert_eq!(r.status, StatusCode::CREATED, "{}", r.body);
            assert_eq!(r.body["tick"], tick);
        }
        tick = s.step(&id, chunk).await["tick"].as_u64().expect("tick");
    }
    assert_eq!(tick, TICKS);
    let stepped = s.get(&format!("/v1/sessions/{id}/summary")).await.body;
    let log = s.get(&signals).await.body;
    assert_eq!(log.as_array().map(Vec::len), Some(2));

    // The same signals, free-running to the same tick.
    let free = s.create("paper-sim1", SEED).await;
    for sig in log.as_array().into_iter().flatten() {
        // In the log `[]` is every robot; the request says so by leaving `robots` out.
        let mut body = json!({"value": sig["value"], "at_tick": sig["tick"]});
        if sig["robots"].as_array().is_some_and(|r| !r.is_empty()) {
            body["robots"] = sig["robots"].clone();
        }
        assert_eq!(
            s.post(&format!("/v1/sessions/{free}/signals"), body)
                .await
                .status,
            StatusCode::CREATED
        );
    }
    let r = s
        .post(
            &format!("/v1/sessions/{free}/run"),
            json!({"until": {"ticks": TICKS}}),
        )
        .await;
    assert_eq!(r.status, StatusCode::ACCEPTED);
    within("free run", s.wait_not_running(&free)).await;
    let free_run = s.get(&format!("/v1/sessions/{free}/summary")).await.body;
    assert_eq!(
        free_run["state_hash"], stepped["state_hash"],
        "free-running differs from stepping"
    );
    // The signals mattered (the hash covers the signal log itself, so compare the biases).
    let plain = s.get(&format!("/v1/sessions/{plain}/summary")).await.body;
    assert_ne!(
        plain["robots"], stepped["robots"],
        "the signals changed no bias"
    );

    // The CLI, given the session's signal log as a file.
    let cli = tokio::task::spawn_blocking(move || {
        swarmstep_tests::run_paper_sim1_with_signals(SEED, TICKS, &log)
    })
    .await
    .expect("cli");
    assert_eq!(
        cli["state_hash"], stepped["state_hash"],
        "HTTP stepping differs from the CLI"
    );
    assert_eq!(
        cli, stepped,
        "the summary is the same JSON object as `run --json`"
    );
}
