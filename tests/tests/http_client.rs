//! The typed HTTP client (`swarmstep_sdk::http`) against the real server, in-process on 127.0.0.1:0.

use std::time::Duration;
use swarmstep_sdk::http::{Client, CreateSession, Error, Status, Until};
use swarmstep_server::{ServeConfig, run};
use swarmstep_tests::{last_json_line, run_ok};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

/// A server running in this process, stopped when dropped (or explicitly, to wait for it).
struct Server {
    base: String,
    stop: Option<oneshot::Sender<()>>,
    task: Option<JoinHandle<std::io::Result<()>>>,
}

async fn start() -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind 127.0.0.1:0");
    let addr = listener.local_addr().expect("local addr");
    let (stop, stopped) = oneshot::channel::<()>();
    let task = tokio::spawn(run(listener, ServeConfig::default(), async {
        let _ = stopped.await;
    }));
    Server {
        base: format!("http://{addr}"),
        stop: Some(stop),
        task: Some(task),
    }
}

impl Server {
    /// A client of this server that ignores any proxy of the environment.
    fn client(&self) -> Client {
        let http = reqwest::Client::builder()
            .no_proxy()
            .build()
            .expect("client");
        Client::with_http(&self.base, http)
    }

    async fn shutdown(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(task) = self.task.take() {
            task.await.expect("server task").expect("server");
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn the_client_drives_a_session_end_to_end() {
    let server = start().await;
    let client = server.client();

    let health = client.health().await.expect("health");
    assert_eq!(health.status, "ok");
    let presets = client.presets().await.expect("presets");
    assert!(
        presets.iter().any(|p| p.name == "paper-sim1"),
        "{presets:?}"
    );
    let config = client.preset("paper-sim1").await.expect("preset");
    assert_eq!(config.name, "paper-sim1");
    let missing = client.preset("no-such-preset").await.unwrap_err();
    assert_eq!(missing.status(), Some(404), "{missing}");
    assert_eq!(missing.api().expect("api error").code, "not_found");

    // The preset's own seed, as `swarmstep run --preset paper-sim1` uses.
    let s = client
        .create_session(&CreateSession::preset("paper-sim1"))
        .await
        .expect("create");
    assert_eq!(s.status, Status::Paused);
    assert_eq!((s.tick, s.rewards), (0, 0));
    assert_eq!(s.preset, "paper-sim1");
    assert_eq!(s.seed, config.seed);
    assert!(s.extra.contains_key("robots"), "{:?}", s.extra);
    assert_eq!(s.attach_key.len(), 32, "a 128-bit attach key in hex: {s:?}");
    let id = s.id.clone();
    assert!(
        client
            .sessions()
            .await
            .expect("sessions")
            .iter()
            .any(|x| x.id == id)
    );

    let step = client.step(&id, 50).await.expect("step");
    assert_eq!((step.tick, step.ticks), (50, 50));
    assert_eq!(step.session.status, Status::Paused);
    assert!(step.interrupted.is_none());
    assert!(step.events.windows(2).all(|w| w[0].seq < w[1].seq));
    assert!(step.events.iter().all(|e| e.event.tick() < 50));

    let running = client.run(&id, Until::Rewards(3)).await.expect("run");
    assert!(
        matches!(running.status, Status::Running | Status::Finished),
        "{running:?}"
    );
    let done = client
        .wait_until_finished(&id, Duration::from_millis(20))
        .await
        .expect("wait");
    assert_eq!(done.status, Status::Finished, "{done:?}");
    assert_eq!(done.rewards, 3);
    assert_eq!(done.extra["stopped_by"], serde_json::json!({"rewards": 3}));
    assert_eq!(client.session(&id).await.expect("session").tick, done.tick);

    let world = client.world(&id).await.expect("world");
    assert_eq!(world.tick, done.tick);
    assert_eq!(world.rewards, 3);
    assert!(!world.robots.is_empty());
    let robot = world.robots[0].id.clone();
    let neurons = client.neurons(&id, &robot).await.expect("neurons");
    assert_eq!(neurons.robot, robot);
    assert!(!neurons.neurons.is_empty());
    let name = neurons.neurons[0].name.clone();
    let one = client.neuron(&id, &robot, &name).await.expect("neuron");
    assert_eq!(one.name, name);
    assert!(one.trace.is_some(), "one neuron comes with its trace");
    let synapses = client.synapses(&id, &robot).await.expect("synapses");
    assert!(!synapses.synapses.is_empty());

    // The summary is `swarmstep run --json`'s, down to the state hash.
    let summary = client.summary(&id).await.expect("summary");
    assert_eq!((summary.rewards, summary.ticks), (3, done.tick));
    let cli = last_json_line(&run_ok(&[
        "run",
        "--preset",
        "paper-sim1",
        "--rewards",
        "3",
        "--json",
    ]));
    assert_eq!(
        cli["state_hash"].as_str(),
        Some(summary.state_hash.as_str())
    );
    assert_eq!(cli["ticks"], serde_json::json!(summary.ticks));

    // A punishment for one robot is recorded in the signal log.
    let robots = vec![robot.clone()];
    let record = client
        .signal(&id, -1.0, Some(&robots), None)
        .await
        .expect("signal");
    assert_eq!(record.tick, done.tick);
    assert_eq!(record.robots, robots);
    assert_eq!(client.signals(&id).await.expect("signals"), vec![record]);

    let bad = client.signal(&id, 2.0, None, None).await.unwrap_err();
    match &bad {
        Error::Api { status, error } => {
            assert_eq!(*status, 422, "{bad}");
            assert_eq!(error.code, "invalid_field");
            assert_eq!(error.field.as_deref(), Some("value"), "{error:?}");
            assert!(error.message.starts_with("value"), "{error:?}");
        }
        other => panic!("expected an API error, got {other:?}"),
    }

    let reset = client.reset(&id).await.expect("reset");
    assert_eq!((reset.tick, reset.status), (0, Status::Paused));
    let not_running = client.pause(&id).await.unwrap_err();
    assert_eq!(not_running.status(), Some(409), "{not_running}");

    client.delete_session(&id).await.expect("delete");
    let gone = client.session(&id).await.unwrap_err();
    assert_eq!(gone.status(), Some(404), "{gone}");
    assert_eq!(gone.api().expect("api error").code, "not_found");

    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread")]
async fn a_dead_server_is_a_transport_error() {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = listener.local_addr().expect("addr");
    drop(listener);
    let http = reqwest::Client::builder()
        .no_proxy()
        .build()
        .expect("client");
    let err = Client::with_http(format!("http://{addr}/"), http)
        .health()
        .await
        .unwrap_err();
    assert!(matches!(err, Error::Transport(_)), "{err:?}");
}
