//! Refused replies reach the brain's user: the server tells a brain why it refused its reply
//! (a signed rejection on the brain's `…/rejected` key, docs/PROTOCOL.md), and the Rust runner
//! says so at once and gives up after `MAX_REJECTIONS` in a row instead of holding the session
//! at its tick without a word.

use anyhow::{Context, Result, bail};
use serde_json::json;

mod common;
use common::{Server, status};
use std::time::Duration;
use swarmstep_proto::{BrainSnapshot, MotorCommand, PROTOCOL_VERSION, SensorFrame};
use swarmstep_sdk::remote::{self, AttachConfig, MAX_REJECTIONS, RemoteError};
use swarmstep_sdk::{Brain, StateHasher};

/// A brain that answers every frame with one bias, whatever the number of colours: every
/// reply breaks the rule "one bias per colour of the frame".
struct OneBias;

impl Brain for OneBias {
    fn step(&mut self, frame: &SensorFrame) -> MotorCommand {
        MotorCommand {
            protocol_version: PROTOCOL_VERSION,
            tick: frame.tick,
            robot: frame.robot.clone(),
            epoch: frame.epoch,
            left: 0.05,
            right: 0.03,
            bias: Some(vec![20.0]),
        }
    }

    fn biases(&self) -> Vec<f64> {
        vec![20.0]
    }

    fn snapshot(&self, _trace_of: Option<&str>) -> BrainSnapshot {
        BrainSnapshot {
            tick: None,
            colours: Vec::new(),
            bias: Vec::new(),
            neurons: Vec::new(),
            synapses: Vec::new(),
        }
    }

    fn hash_state(&self, h: &mut StateHasher) {
        h.str("one bias");
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_runner_whose_replies_are_refused_says_why_and_gives_up() -> Result<()> {
    let server = Server::start()?;
    let (id, key) = server.r1_remote().await?;
    let cfg = AttachConfig::new(vec![server.zenoh.clone()], &id, vec!["r1".into()], &key);
    let runner =
        tokio::spawn(
            async move { remote::run(&cfg, |_| Ok(OneBias), std::future::pending()).await },
        );
    server
        .wait_for(&id, "paused", |s| status(s) == "paused")
        .await?;
    server
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"ticks": 100}}),
        )
        .await?;
    let ended = tokio::time::timeout(Duration::from_secs(60), runner)
        .await
        .context("the runner never gave up on its refused replies")??;
    match ended {
        Err(RemoteError::Rejected { count, message }) => {
            assert_eq!(count, MAX_REJECTIONS);
            assert!(
                message.contains("bias") && message.contains("colours"),
                "the runner has the server's reason: {message}"
            );
        }
        other => bail!("the runner ended with {other:?}, not with the server's rejections"),
    }
    let s = server.get(&format!("/v1/sessions/{id}")).await?;
    assert_eq!(s["tick"], 0, "no refused reply was applied: {s}");
    assert!(
        s["brains"]["r1"]["rejects"].as_u64() >= Some(u64::from(MAX_REJECTIONS)),
        "{s}"
    );
    Ok(())
}
