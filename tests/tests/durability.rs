//! Nothing acknowledged is lost: the real `swarmstep serve --data-dir` is killed with SIGKILL
//! in the middle of its work and started again on the same directory; every session comes back
//! by deterministic replay with the `state_hash` it had at its last durable tick.

use anyhow::{Context, Result, bail};
use reqwest::StatusCode;
use serde_json::{Value, json};
use std::path::Path;
use std::time::{Duration, Instant};
use swarmstep_tests::Serve;

/// A server on `data_dir`; killed (SIGKILL) when dropped.
fn serve(data_dir: &Path) -> Result<Serve> {
    Serve::builder().data_dir(data_dir).start()
}

/// A `paper-sim1` session of `seed`: its id.
async fn create(s: &Serve, seed: u64) -> Result<String> {
    let created = s
        .post(
            "/v1/sessions",
            json!({"preset": "paper-sim1", "seed": seed}),
        )
        .await?;
    Ok(created["id"].as_str().context("id")?.to_string())
}

async fn state_hash(s: &Serve, id: &str) -> Result<String> {
    let summary = s.get(&format!("/v1/sessions/{id}/summary")).await?;
    Ok(summary["state_hash"]
        .as_str()
        .context("state_hash")?
        .to_string())
}

async fn session(s: &Serve, id: &str) -> Result<Value> {
    s.get(&format!("/v1/sessions/{id}")).await
}

/// Wait until `done` holds of the session (generous: a loaded machine is slow, not wrong).
async fn wait_until(
    s: &Serve,
    id: &str,
    what: &str,
    done: impl Fn(&Value) -> bool,
) -> Result<Value> {
    let deadline = Instant::now() + Duration::from_secs(600);
    loop {
        let v = session(s, id).await?;
        if done(&v) {
            return Ok(v);
        }
        if Instant::now() > deadline {
            bail!("session {id} never {what}: {v}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Step in pieces to `tick`.
async fn step_to(s: &Serve, id: &str, tick: u64) -> Result<()> {
    let now = session(s, id).await?["tick"].as_u64().context("tick")?;
    if tick > now {
        s.post(
            &format!("/v1/sessions/{id}/step"),
            json!({"ticks": tick - now}),
        )
        .await?;
    }
    Ok(())
}

fn tick_of(s: &Value) -> u64 {
    s["tick"].as_u64().unwrap_or_default()
}

/// The replay is over (the reason of a session being restored starts with this until then,
/// and says how far the replay is).
fn restored(s: &Value) -> bool {
    !s["reason"]
        .as_str()
        .unwrap_or_default()
        .starts_with("restoring: replaying its journal")
}

#[tokio::test]
async fn kill_9_and_restart_loses_nothing_acknowledged() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let first = serve(dir.path())?;

    // A: stepped, with a punishment scheduled ahead and one delivered.
    let a = create(&first, 11).await?;
    step_to(&first, &a, 200).await?;
    first
        .post(
            &format!("/v1/sessions/{a}/signals"),
            json!({"value": -1.0, "at_tick": 250}),
        )
        .await?;
    first
        .post(&format!("/v1/sessions/{a}/signals"), json!({"value": 0.5}))
        .await?;
    step_to(&first, &a, 300).await?;
    let hash_a = state_hash(&first, &a).await?;

    // B: run to 3 rewards and finished.
    let b = create(&first, 12).await?;
    first
        .post(
            &format!("/v1/sessions/{b}/run"),
            json!({"until": {"rewards": 3}}),
        )
        .await?;
    wait_until(&first, &b, "finished", |s| s["status"] == "finished").await?;
    let hash_b = state_hash(&first, &b).await?;
    let events_b = first.get(&format!("/v1/sessions/{b}/events")).await?;
    let history_b = first.get(&format!("/v1/sessions/{b}/history")).await?;

    // D: deleted, and its directory with it.
    let d = create(&first, 14).await?;
    assert!(dir.path().join("sessions").join(&d).is_dir());
    first.delete(&format!("/v1/sessions/{d}")).await?;
    assert!(
        !dir.path().join("sessions").join(&d).exists(),
        "the directory of deleted {d} is still there"
    );

    // E: ran, then paused.
    let e = create(&first, 15).await?;
    first
        .post(
            &format!("/v1/sessions/{e}/run"),
            json!({"until": {"rewards": 1000}}),
        )
        .await?;
    wait_until(&first, &e, "got a reward", |s| {
        s["rewards"].as_u64() >= Some(1)
    })
    .await?;
    let paused = first
        .post(&format!("/v1/sessions/{e}/pause"), json!({}))
        .await?;
    let hash_e = state_hash(&first, &e).await?;

    // F: finished, then stepped on: a status change, paused again.
    let f = create(&first, 16).await?;
    first
        .post(
            &format!("/v1/sessions/{f}/run"),
            json!({"until": {"rewards": 2}}),
        )
        .await?;
    wait_until(&first, &f, "finished", |s| s["status"] == "finished").await?;
    let stepped = first
        .post(&format!("/v1/sessions/{f}/step"), json!({"ticks": 10}))
        .await?;
    assert_eq!(stepped["session"]["status"], "paused", "{stepped}");
    let hash_f = state_hash(&first, &f).await?;

    // C: free-running when the server dies; durable at every reward.
    let c = create(&first, 13).await?;
    first
        .post(
            &format!("/v1/sessions/{c}/run"),
            json!({"until": {"rewards": 1000}}),
        )
        .await?;
    wait_until(&first, &c, "got two rewards", |s| {
        s["rewards"].as_u64() >= Some(2)
    })
    .await?;
    // Every event a client has seen is durable, the chain completions among them.
    let seen = first.get(&format!("/v1/sessions/{c}/events")).await?;
    let last_reward = seen["events"]
        .as_array()
        .context("events")?
        .iter()
        .filter(|e| e["type"] == "reward")
        .filter_map(|e| e["tick"].as_u64())
        .max()
        .context("no reward event")?;
    drop(first); // SIGKILL

    let second = serve(dir.path())?;
    let list = second.get("/v1/sessions").await?;
    let ids: Vec<&str> = list
        .as_array()
        .context("list")?
        .iter()
        .filter_map(|s| s["id"].as_str())
        .collect();
    assert_eq!(
        ids,
        vec![a.as_str(), b.as_str(), e.as_str(), f.as_str(), c.as_str()]
    );
    for id in &ids {
        wait_until(&second, id, "restored", restored).await?;
    }

    // A: the tick and hash it had when its last step was answered.
    let sa = session(&second, &a).await?;
    assert_eq!(tick_of(&sa), 300, "{sa}");
    assert_eq!(sa["signals"], 2, "{sa}");
    assert_eq!(sa["status"], "paused", "{sa}");
    assert_eq!(state_hash(&second, &a).await?, hash_a);

    // B: finished, with every result.
    let sb = session(&second, &b).await?;
    assert_eq!(sb["status"], "finished", "{sb}");
    assert_eq!(sb["stopped_by"], json!({"rewards": 3}), "{sb}");
    assert_eq!(state_hash(&second, &b).await?, hash_b);
    assert_eq!(
        second.get(&format!("/v1/sessions/{b}/events")).await?,
        events_b
    );
    assert_eq!(
        second.get(&format!("/v1/sessions/{b}/history")).await?,
        history_b
    );

    // E: where the pause left it.
    let se = session(&second, &e).await?;
    assert_eq!(tick_of(&se), tick_of(&paused), "{se}");
    assert_eq!(state_hash(&second, &e).await?, hash_e);

    // F: paused where the step left it, not finished.
    let sf = session(&second, &f).await?;
    assert_eq!(sf["status"], "paused", "{sf}");
    assert_eq!(tick_of(&sf), tick_of(&stepped["session"]), "{sf}");
    assert_eq!(state_hash(&second, &f).await?, hash_f);

    // C: at its last durable tick — at least past the last chain completion a client saw —
    // with the hash an uninterrupted run has there.
    let sc = session(&second, &c).await?;
    assert_eq!(sc["status"], "paused", "{sc}");
    assert!(
        sc["reason"]
            .as_str()
            .unwrap_or_default()
            .contains("was running until"),
        "{sc}"
    );
    assert!(
        tick_of(&sc) > last_reward,
        "restored {sc}, but a reward was seen at tick {last_reward}"
    );
    let reference = create(&second, 13).await?;
    step_to(&second, &reference, tick_of(&sc)).await?;
    assert_eq!(
        state_hash(&second, &c).await?,
        state_hash(&second, &reference).await?
    );

    // New sessions never reuse an id, and a restored session goes on like one never stopped.
    let fresh: u64 = reference.trim_start_matches('s').parse()?;
    let last: u64 = c.trim_start_matches('s').parse()?;
    assert!(fresh > last, "{reference} after {c}");
    step_to(&second, &a, 400).await?;
    let again = create(&second, 11).await?;
    step_to(&second, &again, 200).await?;
    second
        .post(
            &format!("/v1/sessions/{again}/signals"),
            json!({"value": -1.0, "at_tick": 250}),
        )
        .await?;
    second
        .post(
            &format!("/v1/sessions/{again}/signals"),
            json!({"value": 0.5}),
        )
        .await?;
    step_to(&second, &again, 400).await?;
    assert_eq!(
        state_hash(&second, &a).await?,
        state_hash(&second, &again).await?
    );

    // A second crash right after the restore loses nothing either.
    let hash_a = state_hash(&second, &a).await?;
    drop(second);
    let third = serve(dir.path())?;
    wait_until(&third, &a, "restored", restored).await?;
    assert_eq!(tick_of(&session(&third, &a).await?), 400);
    assert_eq!(state_hash(&third, &a).await?, hash_a);
    assert!(session(&third, &d).await.is_err(), "deleted {d} came back");
    Ok(())
}

fn journal_of(data: &Path, id: &str) -> std::path::PathBuf {
    data.join("sessions").join(id).join("journal.jsonl")
}

/// The entry of one journal record (`<crc32c> <json>`), if it is one.
fn entry_of(record: &str) -> Option<Value> {
    let (crc, json) = record.split_once(' ')?;
    (crc.len() == 8).then_some(())?;
    serde_json::from_str(json).ok()
}

fn reason_of(s: &Value) -> &str {
    s["reason"].as_str().unwrap_or_default()
}

/// A damaged line in the middle of a journal cuts nothing: the session comes back `failed`,
/// naming the file and the line, standing where the whole lines before it end, and the file is
/// byte for byte as it was. A damaged first line lists the session failed too. Only a torn last
/// line is cut (and kept aside). A reset sets the damaged journal aside and starts a new one.
#[tokio::test]
async fn a_damaged_journal_is_never_cut_and_its_session_comes_back_failed_naming_the_line()
-> Result<()> {
    let dir = tempfile::tempdir()?;
    let data = dir.path();
    let first = serve(data)?;
    // M: many lines (steps, a signal): one in the middle gets damaged.
    let m = create(&first, 31).await?;
    for tick in [60, 120, 180, 240, 300, 360, 420, 480, 540, 600, 700] {
        step_to(&first, &m, tick).await?;
    }
    first
        .post(
            &format!("/v1/sessions/{m}/signals"),
            json!({"value": -1.0, "at_tick": 800}),
        )
        .await?;
    // H: its first line (the creation) gets damaged.
    let h = create(&first, 32).await?;
    step_to(&first, &h, 30).await?;
    // T: a crash tore its last line.
    let t = create(&first, 33).await?;
    step_to(&first, &t, 90).await?;
    let hash_t = state_hash(&first, &t).await?;
    // L: three acknowledged signals, then one byte of the last record (a whole line) changes.
    let l = create(&first, 34).await?;
    for at in [100, 200, 300] {
        first
            .post(
                &format!("/v1/sessions/{l}/signals"),
                json!({"value": -1.0, "at_tick": at}),
            )
            .await?;
    }
    drop(first);

    let path_m = journal_of(data, &m);
    let text = std::fs::read_to_string(&path_m)?;
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() > 12, "{} lines", lines.len());
    // Line 6 (1-based) loses its closing brace: it fails its checksum.
    let mut damaged_lines: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
    damaged_lines[5] = damaged_lines[5].trim_end_matches('}').to_string();
    let damaged_m = damaged_lines.join("\n") + "\n";
    std::fs::write(&path_m, &damaged_m)?;
    // The whole entries before line 6 end at this tick.
    let durable_m = lines[..5]
        .iter()
        .filter_map(|l| entry_of(l))
        .filter_map(|v| v["tick"].as_u64())
        .max()
        .unwrap_or(0);

    let path_h = journal_of(data, &h);
    let mut damaged_h = std::fs::read(&path_h)?;
    damaged_h[0] = b'#';
    std::fs::write(&path_h, &damaged_h)?;

    let path_t = journal_of(data, &t);
    let whole_t = std::fs::read(&path_t)?;
    let mut torn = whole_t.clone();
    torn.extend_from_slice(b"{\"op\":\"advanced\",\"tic");
    std::fs::write(&path_t, &torn)?;

    let path_l = journal_of(data, &l);
    let mut damaged_l = std::fs::read(&path_l)?;
    let last_start = damaged_l[..damaged_l.len() - 1]
        .iter()
        .rposition(|b| *b == b'\n')
        .context("two lines")?
        + 1;
    let lines_l = damaged_l.iter().filter(|b| **b == b'\n').count();
    let at = damaged_l[last_start..]
        .windows(3)
        .position(|w| w == b"300")
        .context("the last signal's tick")?;
    damaged_l[last_start + at] = b'4';
    std::fs::write(&path_l, &damaged_l)?;

    let second = serve(data)?;
    let list = second.get("/v1/sessions").await?;
    let ids: Vec<&str> = list
        .as_array()
        .context("list")?
        .iter()
        .filter_map(|s| s["id"].as_str())
        .collect();
    assert_eq!(
        ids,
        vec![m.as_str(), h.as_str(), t.as_str(), l.as_str()],
        "{list}"
    );
    for id in &ids {
        wait_until(&second, id, "restored", restored).await?;
    }

    let sm = session(&second, &m).await?;
    assert_eq!(sm["status"], "failed", "{sm}");
    let why = sm["error"].as_str().unwrap_or_default();
    assert!(
        why.contains(&format!("sessions/{m}/journal.jsonl line 6")),
        "{sm}"
    );
    assert!(
        !why.contains(&*data.to_string_lossy()),
        "no server path: {why}"
    );
    assert_eq!(tick_of(&sm), durable_m, "{sm}");
    assert_eq!(
        std::fs::read_to_string(&path_m)?,
        damaged_m,
        "the damaged journal was changed"
    );
    // A failed session refuses to go on until it is reset.
    let (status, body) = second
        .try_post(&format!("/v1/sessions/{m}/step"), json!({"ticks": 1}))
        .await?;
    assert_eq!(status, StatusCode::CONFLICT, "{body}");

    let sh = session(&second, &h).await?;
    assert_eq!(sh["status"], "failed", "{sh}");
    assert!(
        sh["error"]
            .as_str()
            .unwrap_or_default()
            .contains(&format!("sessions/{h}/journal.jsonl line 1")),
        "{sh}"
    );
    assert!(
        std::fs::read(&path_h)? == damaged_h,
        "the damaged journal was changed"
    );

    let st = session(&second, &t).await?;
    assert_eq!(st["status"], "paused", "{st}");
    assert_eq!(tick_of(&st), 90, "{st}");
    assert_eq!(state_hash(&second, &t).await?, hash_t);
    // Only the torn line is cut: the whole ones stay, and whole lines follow.
    let now_t = String::from_utf8(std::fs::read(&path_t)?)?;
    let whole_t = String::from_utf8(whole_t)?;
    assert!(now_t.starts_with(&whole_t), "{now_t}");
    assert!(
        now_t[whole_t.len()..]
            .lines()
            .all(|l| entry_of(l).is_some()),
        "{now_t}"
    );
    assert_eq!(
        std::fs::read(data.join("sessions").join(&t).join("journal.torn"))?,
        b"{\"op\":\"advanced\",\"tic"
    );

    // A whole last record that fails its checksum is damage, not a torn line: the session is
    // failed, naming the line, and the file is as it was (no signal is dropped silently).
    let sl = session(&second, &l).await?;
    assert_eq!(sl["status"], "failed", "{sl}");
    assert!(
        sl["error"].as_str().unwrap_or_default().contains(&format!(
            "sessions/{l}/journal.jsonl line {lines_l}: its checksum"
        )),
        "{sl}"
    );
    assert!(
        std::fs::read(&path_l)? == damaged_l,
        "the damaged journal was changed"
    );
    assert!(!data.join("sessions").join(&l).join("journal.torn").exists());

    // A reset keeps the damaged journal beside a new one; the session is durable again.
    let reset = second
        .post(&format!("/v1/sessions/{m}/reset"), json!({}))
        .await?;
    assert_eq!(reset["status"], "paused", "{reset}");
    assert_eq!(
        std::fs::read_to_string(
            data.join("sessions")
                .join(&m)
                .join("journal.damaged-1.jsonl")
        )?,
        damaged_m
    );
    step_to(&second, &m, 40).await?;
    let hash_m = state_hash(&second, &m).await?;
    // The one that cannot be read at all can be deleted, and is gone for good.
    second.delete(&format!("/v1/sessions/{h}")).await?;
    assert!(!data.join("sessions").join(&h).exists());
    drop(second);

    let third = serve(data)?;
    wait_until(&third, &m, "restored", restored).await?;
    let sm = session(&third, &m).await?;
    assert_eq!(
        (sm["status"].as_str(), tick_of(&sm)),
        (Some("paused"), 40),
        "{sm}"
    );
    assert_eq!(state_hash(&third, &m).await?, hash_m);
    assert!(session(&third, &h).await.is_err(), "deleted {h} came back");
    let fresh = create(&third, 1).await?;
    assert!(
        fresh.trim_start_matches('s').parse::<u64>()? > t.trim_start_matches('s').parse()?,
        "{fresh} reuses an id"
    );
    Ok(())
}

/// Post signals far in the future until the session's journal nearly fills its last page, so
/// that a full disk refuses its next few lines at once (tmpfs keeps writing into a file's last
/// page after the disk is full).
async fn nearly_fill_the_journals_page(s: &Serve, data: &Path, id: &str) -> Result<()> {
    let path = journal_of(data, id);
    while std::fs::metadata(&path)?.len() % 4096 < 4096 - 200 {
        s.post(
            &format!("/v1/sessions/{id}/signals"),
            json!({"value": 0.0, "at_tick": 900_000}),
        )
        .await?;
    }
    Ok(())
}

/// With the data dir on a real 256 KiB tmpfs that fills up while a session runs: the session
/// fails, every mutating request is then refused with 503 `not_durable` (and none is applied,
/// as a kill -9 shows), creating a session is refused with the same code, `/healthz` says the
/// data dir takes no writes, and once there is room again the session takes requests and they
/// are durable.
#[tokio::test]
async fn on_a_full_disk_nothing_is_acknowledged_that_is_not_durable_on_tmpfs() -> Result<()> {
    let test = "durability::on_a_full_disk_nothing_is_acknowledged_that_is_not_durable_on_tmpfs";
    let Some(fs) = swarmstep_tests::Tmpfs::mount("256k", test) else {
        return Ok(());
    };
    let data = fs.path();
    let first = serve(data)?;
    let id = create(&first, 41).await?;
    step_to(&first, &id, 100).await?;
    nearly_fill_the_journals_page(&first, data, &id).await?;
    let signals = session(&first, &id).await?["signals"].clone();
    first
        .post(
            &format!("/v1/sessions/{id}/run"),
            json!({"until": {"rewards": 1_000_000}}),
        )
        .await?;
    wait_until(&first, &id, "got a reward", |s| {
        s["rewards"].as_u64() >= Some(1)
    })
    .await?;
    let filler = fs.fill();
    let failed = wait_until(&first, &id, "failed", |s| s["status"] == "failed").await?;
    let not_durable = failed["not_durable"].as_str().unwrap_or_default();
    assert!(not_durable.contains("No space left on device"), "{failed}");
    assert!(
        failed["error"]
            .as_str()
            .unwrap_or_default()
            .contains("journal"),
        "{failed}"
    );

    for (path, body) in [
        ("reset", json!({})),
        ("signals", json!({"value": -1.0})),
        ("step", json!({"ticks": 5})),
        ("run", json!({"until": {"rewards": 3}})),
        ("pause", json!({})),
    ] {
        let (status, answer) = first
            .try_post(&format!("/v1/sessions/{id}/{path}"), body)
            .await?;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{path}: {answer}");
        assert_eq!(answer["error"]["code"], "not_durable", "{path}: {answer}");
        assert!(
            answer["error"]["message"]
                .as_str()
                .unwrap_or_default()
                .contains("No space left"),
            "{path}: {answer}"
        );
    }
    let (status, answer) = first
        .try_post("/v1/sessions", json!({"preset": "paper-sim1"}))
        .await?;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{answer}");
    assert_eq!(answer["error"]["code"], "not_durable", "{answer}");
    let health = first.get("/healthz").await?;
    assert_eq!(health["status"], "degraded", "{health}");
    assert_eq!(health["data_dir"]["writable"], false, "{health}");
    assert_eq!(health["data_dir"]["not_durable"], json!([id]), "{health}");
    assert_eq!(
        first.get("/v1/sessions").await?.as_array().map(Vec::len),
        Some(1)
    );
    drop(first);

    // Started again on the full disk: the session is back at its last durable tick, with none
    // of the refused requests applied.
    let second = serve(data)?;
    wait_until(&second, &id, "restored", restored).await?;
    let back = session(&second, &id).await?;
    assert_eq!(back["status"], "paused", "{back}");
    assert!(reason_of(&back).contains("was running until"), "{back}");
    assert!(tick_of(&back) >= 100, "{back}");
    assert!(tick_of(&back) <= tick_of(&failed), "{back}");
    assert_eq!(back["signals"], signals, "{back}");
    let health = second.get("/healthz").await?;
    assert_eq!(health["data_dir"]["writable"], false, "{health}");

    // Room again: the session takes requests, and they are durable.
    std::fs::remove_file(&filler)?;
    let (status, answer) = second
        .try_post(
            &format!("/v1/sessions/{id}/signals"),
            json!({"value": -1.0}),
        )
        .await?;
    assert_eq!(status, StatusCode::CREATED, "{answer}");
    let stepped = second
        .post(&format!("/v1/sessions/{id}/step"), json!({"ticks": 10}))
        .await?;
    let hash = state_hash(&second, &id).await?;
    let health = second.get("/healthz").await?;
    assert_eq!(health["status"], "ok", "{health}");
    drop(second);
    let third = serve(data)?;
    wait_until(&third, &id, "restored", restored).await?;
    let again = session(&third, &id).await?;
    assert_eq!(tick_of(&again), tick_of(&stepped["session"]), "{again}");
    assert_eq!(
        again["signals"].as_u64(),
        signals.as_u64().map(|n| n + 1),
        "{again}"
    );
    assert_eq!(state_hash(&third, &id).await?, hash);
    Ok(())
}

/// A data dir that is read-only when the server starts (a real read-only tmpfs): every session
/// is still listed and readable, as it was, marked not durable; `/healthz` says the data dir
/// takes no writes; changes and new sessions are refused with 503 `not_durable`.
#[tokio::test]
async fn a_read_only_data_dir_lists_every_session_and_refuses_changes_on_tmpfs() -> Result<()> {
    let test = "durability::a_read_only_data_dir_lists_every_session_and_refuses_changes_on_tmpfs";
    let Some(fs) = swarmstep_tests::Tmpfs::mount("8m", test) else {
        return Ok(());
    };
    let data = fs.path();
    let first = serve(data)?;
    let a = create(&first, 51).await?;
    step_to(&first, &a, 50).await?;
    let b = create(&first, 52).await?;
    first
        .post(
            &format!("/v1/sessions/{b}/run"),
            json!({"until": {"rewards": 2}}),
        )
        .await?;
    wait_until(&first, &b, "finished", |s| s["status"] == "finished").await?;
    let (hash_a, hash_b) = (state_hash(&first, &a).await?, state_hash(&first, &b).await?);
    drop(first);
    fs.remount(true);

    let second = serve(data)?;
    let list = second.get("/v1/sessions").await?;
    assert_eq!(list.as_array().map(Vec::len), Some(2), "{list}");
    for id in [&a, &b] {
        wait_until(&second, id, "restored", restored).await?;
    }
    let sa = session(&second, &a).await?;
    assert_eq!(
        (sa["status"].as_str(), tick_of(&sa)),
        (Some("paused"), 50),
        "{sa}"
    );
    assert!(
        sa["not_durable"]
            .as_str()
            .unwrap_or_default()
            .contains("Read-only file system"),
        "{sa}"
    );
    assert_eq!(state_hash(&second, &a).await?, hash_a);
    assert_eq!(session(&second, &b).await?["status"], "finished");
    assert_eq!(state_hash(&second, &b).await?, hash_b);
    let health = second.get("/healthz").await?;
    assert_eq!(health["status"], "degraded", "{health}");
    assert_eq!(health["data_dir"]["writable"], false, "{health}");
    assert_eq!(health["data_dir"]["not_durable"], json!([a, b]), "{health}");
    for (path, body) in [
        (format!("/v1/sessions/{a}/step"), json!({"ticks": 5})),
        (format!("/v1/sessions/{a}/signals"), json!({"value": 1.0})),
        (format!("/v1/sessions/{b}/reset"), json!({})),
        ("/v1/sessions".to_string(), json!({"preset": "paper-sim1"})),
    ] {
        let (status, answer) = second.try_post(&path, body).await?;
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{path}: {answer}");
        assert_eq!(answer["error"]["code"], "not_durable", "{path}: {answer}");
    }
    let (status, answer) = second
        .send(
            second
                .http
                .delete(format!("{}/v1/sessions/{a}", second.url)),
        )
        .await?;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{answer}");
    assert_eq!(
        tick_of(&session(&second, &a).await?),
        50,
        "nothing was applied"
    );
    drop(second);
    fs.remount(false);
    Ok(())
}

/// A request that gives up waiting for a busy session (here: one replaying a long journal)
/// answers 503 `busy` and is never applied — a client that retries it gets it applied once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_busy_answer_means_not_applied() -> Result<()> {
    use swarmstep_server::hosting::Limits;
    use swarmstep_server::{ServeConfig, run};
    async fn start(
        config: ServeConfig,
    ) -> Result<(
        String,
        tokio::sync::oneshot::Sender<()>,
        tokio::task::JoinHandle<std::io::Result<()>>,
    )> {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let url = format!("http://{}", listener.local_addr()?);
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(run(listener, config, async {
            let _ = stopped.await;
        }));
        Ok((url, stop, task))
    }
    let dir = tempfile::tempdir()?;
    let config = |reply_ms| ServeConfig {
        data_dir: Some(dir.path().to_path_buf()),
        limits: Limits {
            reply_timeout: Duration::from_millis(reply_ms),
            ..Limits::default()
        },
        ..ServeConfig::default()
    };
    let http = reqwest::Client::builder().no_proxy().build()?;
    let (url, stop, task) = start(config(10_000)).await?;
    let s: Value = http
        .post(format!("{url}/v1/sessions"))
        .json(&json!({"preset": "paper-sim1", "seed": 61}))
        .send()
        .await?
        .json()
        .await?;
    let id = s["id"].as_str().context("id")?.to_string();
    let stepped = http
        .post(format!("{url}/v1/sessions/{id}/step"))
        .json(&json!({"ticks": 4000}))
        .send()
        .await?;
    assert!(stepped.status().is_success());
    let _ = stop.send(());
    task.await??;

    // Restoring replays 4000 ticks; requests give up after 20 ms meanwhile.
    let (url, stop, task) = start(config(20)).await?;
    let mut busy = 0;
    for (path, body) in [
        ("signals", json!({"value": -1.0, "at_tick": 5000})),
        ("reset", json!({})),
        ("run", json!({"until": {"rewards": 1000}})),
    ] {
        let res = http
            .post(format!("{url}/v1/sessions/{id}/{path}"))
            .json(&body)
            .send()
            .await?;
        let status = res.status();
        let answer: Value = res.json().await?;
        if status == StatusCode::SERVICE_UNAVAILABLE {
            assert_eq!(answer["error"]["code"], "busy", "{path}: {answer}");
            assert!(
                answer["error"]["message"]
                    .as_str()
                    .unwrap_or_default()
                    .contains("not applied"),
                "{answer}"
            );
            busy += 1;
        } else {
            panic!("{path} answered {status} while the session restored: {answer}");
        }
    }
    assert_eq!(busy, 3);
    let deadline = Instant::now() + Duration::from_secs(600);
    let restored_session = loop {
        let s: Value = http
            .get(format!("{url}/v1/sessions/{id}"))
            .send()
            .await?
            .json()
            .await?;
        if restored(&s) {
            break s;
        }
        assert!(Instant::now() < deadline, "never restored: {s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    // None of the three was applied: no signal, no reset, no run.
    assert_eq!(restored_session["tick"], 4000, "{restored_session}");
    assert_eq!(restored_session["signals"], 0, "{restored_session}");
    assert_eq!(restored_session["status"], "paused", "{restored_session}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    let later: Value = http
        .get(format!("{url}/v1/sessions/{id}"))
        .send()
        .await?
        .json()
        .await?;
    assert_eq!(
        (
            later["tick"].as_u64(),
            later["signals"].as_u64(),
            later["status"].as_str()
        ),
        (Some(4000), Some(0), Some("paused")),
        "{later}"
    );
    let _ = stop.send(());
    task.await??;
    Ok(())
}
