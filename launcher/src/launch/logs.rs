//! Log forwarding: every line the mesh's processes write to stderr is published on
//! `hexmesh/log` (the recorder writes it as a Foxglove log message).

use super::*;

/// Where the child processes' stderr lines go to be published on `hexmesh/log`.
/// A process's name and one of its lines; `None` stops the forwarder.
pub(crate) type LogMsg = Option<(String, String)>;

pub(crate) static LOG_TX: std::sync::OnceLock<std::sync::Mutex<std::sync::mpsc::Sender<LogMsg>>> =
    std::sync::OnceLock::new();

/// Publishes every line the mesh's processes write to stderr on `hexmesh/log` (the recorder
/// writes them as Foxglove log messages), from its own thread and iceoryx2 node.
pub(crate) struct LogForwarder {
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Foxglove's level of a `tracing` line (the level follows the timestamp); a line without
/// one (a panic, a backtrace) is an error if it says "panicked", otherwise info.
pub fn log_level(line: &str) -> u32 {
    // `--log-format json`: the object's "level"
    if line.starts_with('{') {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(line) {
            if let Some(l) = v["level"].as_str() {
                return match l {
                    "TRACE" | "DEBUG" => 1,
                    "WARN" => 3,
                    "ERROR" => 4,
                    _ => 2,
                };
            }
        }
    }
    for (word, level) in [
        ("TRACE", 1),
        ("DEBUG", 1),
        ("INFO", 2),
        ("WARN", 3),
        ("ERROR", 4),
    ] {
        if line.split_whitespace().take(3).any(|w| w == word) {
            return level;
        }
    }
    if line.contains("panicked") {
        4
    } else {
        2
    }
}

/// The line without terminal colour codes (ESC [ ... letter).
pub fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut it = line.chars().peekable();
    while let Some(c) = it.next() {
        if c == '\u{1b}' && it.peek() == Some(&'[') {
            for d in it.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

impl LogForwarder {
    pub(crate) fn start(
        domain: &str,
        services: &hexmesh_config::ServicesSection,
        clock: ClockMode,
    ) -> Result<Self> {
        let (tx, rx) = std::sync::mpsc::channel::<LogMsg>();
        // one launch per process, but a second would get the new channel
        let slot = LOG_TX.get_or_init(|| std::sync::Mutex::new(tx.clone()));
        *slot.lock().unwrap_or_else(|e| e.into_inner()) = tx;
        let cfg = domain_config(domain)?;
        let services = services.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let made = hexmesh_mesh::create_node("hexmesh-launcher-log", &cfg).and_then(|node| {
                let p = hexmesh_mesh::publisher::<ipc_types::LogLine>(
                    &node,
                    names::LOG,
                    &services,
                    clock,
                )?;
                Ok((node, p))
            });
            let (node, publisher) = match made {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let mut seq = 0;
            while let Ok(Some((name, line))) = rx.recv() {
                seq += 1;
                let line = strip_ansi(&line);
                let l = ipc_types::LogLine::new(
                    seq,
                    hexmesh_mesh::now_ns(),
                    log_level(&line),
                    &name,
                    &line,
                );
                let _ = hexmesh_mesh::publish(&publisher, l);
            }
            drop(publisher);
            drop(node);
        });
        ready_rx
            .recv()
            .map_err(|_| anyhow::anyhow!("log forwarder died"))?
            .context("starting the log forwarder")?;
        Ok(LogForwarder {
            thread: Some(thread),
        })
    }

    pub(crate) fn stop(mut self) {
        if let Some(tx) = LOG_TX.get() {
            let _ = tx.lock().map(|tx| tx.send(None));
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod log_tests {
    use super::*;

    #[test]
    fn log_lines_keep_their_level_and_lose_their_colours() {
        let l =
            "\u{1b}[2m2026-12-13T15:07:01.454059Z\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m did not stop";
        let s = strip_ansi(l);
        assert_eq!(s, "2026-12-13T15:07:01.454059Z  WARN did not stop");
        assert_eq!(log_level(&s), 3);
        assert_eq!(log_level("2026-12-13T15:07:01Z ERROR boom"), 4);
        assert_eq!(log_level("thread 'main' panicked at src/x.rs:1:1:"), 4);
        assert_eq!(log_level("   0: backtrace frame"), 2);
    }

    #[test]
    fn json_log_lines_keep_their_level() {
        let warn = r#"{"timestamp":"2026-12-23T21:00:00Z","level":"WARN","fields":{"message":"robot silent"}}"#;
        assert_eq!(log_level(warn), 3);
        assert_eq!(log_level(&warn.replace("WARN", "ERROR")), 4);
        assert_eq!(log_level(&warn.replace("WARN", "INFO")), 2);
        // a brace that is not a JSON log line: by its words
        assert_eq!(log_level("{ ERROR: not json"), 2);
        assert_eq!(log_level("{ x ERROR"), 4);
    }
}
