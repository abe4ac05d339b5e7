//! The server the tests talk to over real HTTP on a free port, and a
//! client of it: by default in this process ([`Server::start`], on its own
//! runtime thread, stopped gracefully when dropped); a real `avmfss serve`
//! process for the tests that kill, restart, signal it or read its log
//! ([`Server::process`]).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use avmfss::service::server::ServeConfig;
use serde_json::Value;

use super::in_process::InProcess;

pub struct Server {
    /// The server process, if it is one.
    pub child: Option<Child>,
    /// The server in this process, if it is one (neither: a client of a
    /// server started otherwise).
    in_process: Option<InProcess>,
    pub base: String,
    agent: ureq::Agent,
    /// The server's log lines so far.
    log: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
}

/// `avmfss serve`'s arguments, as the command line reads them.
#[derive(clap::Parser)]
struct ServeLine {
    #[command(flatten)]
    serve: avmfss::cli::serve::ServeArgs,
}

impl Server {
    /// Starts a server in this process on `db`, with `avmfss serve`'s
    /// arguments `args`, on a free port.
    pub fn start(db: &Path, args: &[&str]) -> Server {
        let line = [
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db.to_str().unwrap(),
        ]
        .into_iter()
        .chain(args.iter().copied());
        let config = <ServeLine as clap::Parser>::try_parse_from(line)
            .expect("serve's arguments")
            .serve
            .into_config()
            .expect("a server's configuration");
        Server::in_process(config)
    }

    /// Starts a server in this process from a configuration only a library
    /// caller can give (an analysis hook, say).
    pub fn in_process(config: ServeConfig) -> Server {
        let server = InProcess::start(config);
        let mut client = Server::client(&server.base);
        client.in_process = Some(server);
        client
    }

    /// Starts `avmfss serve` on `db` and waits for its `listening on` line.
    pub fn process(db: &Path, args: &[&str]) -> Server {
        Server::process_at(db, "127.0.0.1:0", args)
    }

    /// The same at a given address (a restart on the port pilots know).
    pub fn process_at(db: &Path, addr: &str, args: &[&str]) -> Server {
        Server::process_with(db, addr, args, &[])
    }

    /// The same with environment variables set for the server.
    pub fn process_with(db: &Path, addr: &str, args: &[&str], env: &[(&str, &Path)]) -> Server {
        let mut child = crate::support::avmfss()
            .args(["serve", "--addr", addr, "--db", db.to_str().unwrap()])
            .args(args)
            .envs(env.iter().map(|(k, v)| (*k, *v)))
            .env("RUST_LOG", "info")
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .expect("the server starts");
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        let log = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        // Keep draining stderr so the server never blocks on a full pipe.
        let lines = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(at) = line.find("listening on http://") {
                    let _ = tx.send(line[at + "listening on ".len()..].trim().to_string());
                }
                lines.lock().unwrap().push(line);
            }
        });
        let base = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("the server logs its address");
        let mut server = Server::client(&base);
        server.child = Some(child);
        server.log = log;
        server
    }

    /// The same requests against a server at `base`.
    pub fn client(base: &str) -> Server {
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_global(Some(Duration::from_secs(30)))
            .build()
            .into();
        Server {
            child: None,
            in_process: None,
            base: base.to_string(),
            agent,
            log: Default::default(),
        }
    }

    pub fn get(&self, path: &str) -> (u16, Value) {
        let (status, text) = self.get_text(path);
        (status, serde_json::from_str(&text).unwrap_or(Value::Null))
    }

    /// How many of the server's log lines so far contain `text` (a server
    /// process's: one in this process logs nowhere).
    pub fn logged(&self, text: &str) -> usize {
        assert!(
            self.child.is_some(),
            "only a server process has a log: start it with Server::process"
        );
        self.log
            .lock()
            .unwrap()
            .iter()
            .filter(|l| l.contains(text))
            .count()
    }

    /// A GET whose body is text (a CSV table).
    pub fn get_text(&self, path: &str) -> (u16, String) {
        let mut response = self
            .agent
            .get(format!("{}{path}", self.base))
            .call()
            .expect("GET answered");
        let status = response.status().as_u16();
        (
            status,
            response.body_mut().read_to_string().unwrap_or_default(),
        )
    }

    pub fn post(&self, path: &str, body: &str) -> (u16, Value) {
        self.post_with(path, body, None)
    }

    pub fn post_with(&self, path: &str, body: &str, token: Option<&str>) -> (u16, Value) {
        let mut request = self
            .agent
            .post(format!("{}{path}", self.base))
            .header("content-type", "application/json");
        if let Some(t) = token {
            request = request.header("authorization", format!("Bearer {t}"));
        }
        let mut response = request.send(body).expect("POST answered");
        let status = response.status().as_u16();
        (
            status,
            response.body_mut().read_json().unwrap_or(Value::Null),
        )
    }

    /// Polls the campaign until `done` (or the deadline).
    pub fn wait_done(&self, id: i64, within: Duration) -> Value {
        let deadline = Instant::now() + within;
        loop {
            let (_, c) = self.get(&format!("/api/campaigns/{id}"));
            if c["state"] == "done" {
                return c;
            }
            assert!(
                Instant::now() < deadline,
                "campaign {id} not done in time: {c}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Polls until some worker or pilot holds a lease (or the deadline).
    pub fn wait_for_a_lease(&self, within: Duration) {
        super::wait_until("a job to be leased", within, || {
            let (_, w) = self.get("/api/workers");
            w.as_array().is_some_and(|w| !w.is_empty())
        });
    }

    /// Kills with SIGKILL and reaps the process.
    pub fn kill(mut self) {
        let mut child = self
            .child
            .take()
            .expect("only a process can be killed: start it with Server::process");
        let _ = child.kill();
        let _ = child.wait();
    }

    /// Sends SIGTERM and waits for the exit.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        let mut child = self
            .child
            .take()
            .expect("only a process can be signalled: start it with Server::process");
        let pid = child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        child.wait().unwrap()
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
