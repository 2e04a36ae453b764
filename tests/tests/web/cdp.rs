//! A minimal Chrome DevTools Protocol client for the browser test: Debian's Chromium, headless,
//! driven over `--remote-debugging-pipe` (NUL-delimited JSON on file descriptors 3 and 4), so it
//! needs no WebSocket, no driver binary and no crate beyond serde_json.

use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Where Debian puts Chromium; `CHROMIUM` overrides.
const DEFAULT_CHROMIUM: &str = "/usr/bin/chromium";
/// How long one protocol call may take.
const CALL_TIMEOUT: Duration = Duration::from_secs(60);

/// A headless Chromium with one page open, closed (and killed) when dropped.
pub struct Page {
    child: Child,
    to_browser: ChildStdin,
    from_browser: mpsc::Receiver<Value>,
    next_id: u64,
    session: String,
    /// Console errors and uncaught exceptions of the page, for failure messages.
    pub console: Vec<String>,
    log: PathBuf,
    _profile: tempfile::TempDir,
}

fn chromium_path() -> PathBuf {
    let path = std::env::var_os("CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(DEFAULT_CHROMIUM));
    assert!(
        path.exists(),
        "Chromium is not installed at {}: the web page test needs a real browser. \
         Install it with `apt-get install chromium` (tests/run does), or set CHROMIUM to a Chromium binary.",
        path.display()
    );
    path
}

impl Page {
    /// Start Chromium headless with a fresh profile and open a `width`×`height` page.
    pub fn launch(width: u32, height: u32) -> Page {
        let chromium = chromium_path();
        let profile = tempfile::tempdir().expect("profile dir");
        let log = profile.path().join("chromium.log");
        let log_file = std::fs::File::create(&log).expect("chromium log");
        let flags = [
            "--headless".to_string(),
            "--no-sandbox".into(),
            "--disable-gpu".into(),
            "--disable-background-networking".into(),
            "--disable-component-update".into(),
            "--disable-sync".into(),
            "--no-first-run".into(),
            "--no-default-browser-check".into(),
            "--disable-quic".into(),
            "--disable-dev-shm-usage".into(),
            "--hide-scrollbars".into(),
            "--mute-audio".into(),
            "--remote-debugging-pipe".into(),
            format!("--window-size={width},{height}"),
            format!(
                "--user-data-dir={}",
                profile.path().join("profile").display()
            ),
            "about:blank".into(),
        ];
        // The pipe protocol talks on fds 3 (commands in) and 4 (answers out): the shell maps our
        // stdin and stdout pipes onto them, and Chromium's own stdout onto its log.
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(r#"exec "$0" "$@" 3<&0 4>&1 0</dev/null 1>&2"#)
            .arg(&chromium)
            .args(&flags)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::from(log_file))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {}: {e}", chromium.display()));
        let to_browser = child.stdin.take().expect("stdin pipe");
        let out = child.stdout.take().expect("stdout pipe");
        let (tx, from_browser) = mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(out);
            let mut buf = Vec::new();
            loop {
                buf.clear();
                match reader.read_until(0, &mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
                if buf.last() == Some(&0) {
                    buf.pop();
                }
                if let Ok(v) = serde_json::from_slice::<Value>(&buf)
                    && tx.send(v).is_err()
                {
                    return;
                }
            }
        });
        let mut page = Page {
            child,
            to_browser,
            from_browser,
            next_id: 0,
            session: String::new(),
            console: Vec::new(),
            log,
            _profile: profile,
        };
        let target = page.call_on(None, "Target.createTarget", json!({"url": "about:blank"}));
        let target_id = target["targetId"].as_str().expect("targetId").to_string();
        let attached = page.call_on(
            None,
            "Target.attachToTarget",
            json!({"targetId": target_id, "flatten": true}),
        );
        page.session = attached["sessionId"]
            .as_str()
            .expect("sessionId")
            .to_string();
        page.call("Runtime.enable", json!({}));
        page.call("Page.enable", json!({}));
        page.resize(width, height);
        page
    }

    /// The tail of Chromium's own log, for failure messages.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(15)..].join("\n")
    }

    fn call_on(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).expect("serialise");
        bytes.push(0);
        if let Err(e) = self
            .to_browser
            .write_all(&bytes)
            .and_then(|()| self.to_browser.flush())
        {
            panic!(
                "Chromium is gone ({e}) during {method}; its log:\n{}",
                self.log_tail()
            );
        }
        let deadline = Instant::now() + CALL_TIMEOUT;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let reply = match self.from_browser.recv_timeout(left) {
                Ok(v) => v,
                Err(e) => panic!(
                    "no answer from Chromium to {method} ({e}); its log:\n{}",
                    self.log_tail()
                ),
            };
            if reply["id"].as_u64() == Some(id) {
                if let Some(err) = reply.get("error") {
                    panic!("{method} failed: {err}");
                }
                return reply["result"].clone();
            }
            self.note_event(&reply);
        }
    }

    fn note_event(&mut self, ev: &Value) {
        match ev["method"].as_str() {
            Some("Runtime.exceptionThrown") => {
                let d = &ev["params"]["exceptionDetails"];
                self.console.push(format!(
                    "uncaught: {} {}",
                    d["text"], d["exception"]["description"]
                ));
            }
            Some("Runtime.consoleAPICalled") if ev["params"]["type"] == "error" => {
                let args: Vec<String> = ev["params"]["args"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .map(|x| {
                                x.get("value")
                                    .or(x.get("description"))
                                    .map(|v| v.to_string())
                                    .unwrap_or_default()
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                self.console
                    .push(format!("console.error: {}", args.join(" ")));
            }
            _ => {}
        }
    }

    /// A protocol call on the page.
    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let session = self.session.clone();
        self.call_on(Some(&session), method, params)
    }

    pub fn resize(&mut self, width: u32, height: u32) {
        self.call(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}),
        );
    }

    pub fn navigate(&mut self, url: &str) {
        let r = self.call("Page.navigate", json!({"url": url}));
        assert!(
            r.get("errorText").is_none(),
            "cannot open {url}: {}",
            r["errorText"]
        );
    }

    /// Evaluate `js` in the page (promises are awaited) and return its value as JSON.
    pub fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true, "awaitPromise": true}),
        );
        if let Some(ex) = r.get("exceptionDetails") {
            panic!(
                "script failed: {}\n{js}",
                ex["exception"]["description"].as_str().unwrap_or("?")
            );
        }
        r["result"]["value"].clone()
    }

    /// Click the element `selector` the way a user does: a mouse press and release at its centre
    /// (so a hidden, covered or disabled control does not count as clicked).
    pub fn click(&mut self, selector: &str) {
        let sel = serde_json::to_string(selector).expect("selector");
        let at = self.eval(&format!(
            "(() => {{ const e = document.querySelector({sel}); if (!e) return null; \
             e.scrollIntoView({{block: 'center'}}); const r = e.getBoundingClientRect(); \
             return [r.x + r.width / 2, r.y + r.height / 2, e.disabled === true]; }})()"
        ));
        let (Some(x), Some(y)) = (at[0].as_f64(), at[1].as_f64()) else {
            panic!("no element {selector} on the page");
        };
        assert_eq!(at[2], json!(false), "{selector} is disabled");
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1}),
            );
        }
    }

    /// Save a PNG of the whole page (the viewport grown to the page's height) to `path`.
    pub fn screenshot(&mut self, path: &Path) {
        self.capture(path, json!({"format": "png"}), 1.0);
    }

    /// Save a small JPEG of the whole page, scaled by `scale` (for the docs).
    pub fn screenshot_small(&mut self, path: &Path, scale: f64) {
        self.capture(path, json!({"format": "jpeg", "quality": 72}), scale);
    }

    fn capture(&mut self, path: &Path, mut params: Value, scale: f64) {
        let size = self
            .eval("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]");
        let (w, h) = (
            size[0].as_u64().unwrap_or(1600) as u32,
            size[1].as_u64().unwrap_or(1200) as u32,
        );
        self.resize(w, h);
        // Let the page redraw at its new size.
        std::thread::sleep(Duration::from_millis(300));
        params["clip"] = json!({"x": 0, "y": 0, "width": w, "height": h, "scale": scale});
        params["captureBeyondViewport"] = json!(false);
        let shot = self.call("Page.captureScreenshot", params);
        let data = shot["data"].as_str().expect("screenshot data");
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).expect("artifact dir");
        }
        std::fs::write(path, base64_decode(data)).expect("write screenshot");
    }
}

impl Drop for Page {
    fn drop(&mut self) {
        // Ask politely, then make sure: a test must not leave a browser behind.
        let mut bytes =
            serde_json::to_vec(&json!({"id": 0, "method": "Browser.close"})).unwrap_or_default();
        bytes.push(0);
        let _ = self.to_browser.write_all(&bytes);
        let _ = self.to_browser.flush();
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Standard base64 (the protocol's encoding of binary data).
fn base64_decode(s: &str) -> Vec<u8> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for v in s.bytes().filter_map(value) {
        acc = (acc << 6) | v;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    out
}

#[test]
fn base64_decodes_what_the_protocol_sends() {
    assert_eq!(base64_decode("aGVsbG8="), b"hello");
    assert_eq!(base64_decode("iVBORw=="), [0x89, b'P', b'N', b'G']);
}
