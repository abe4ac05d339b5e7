//! A server in this process, on its own runtime thread: started, and
//! stopped gracefully when dropped.

use std::sync::mpsc;
use std::time::Duration;

use avmfss::service::server::{start, ServeConfig};

/// The server, and the channel that stops it when dropped.
pub struct InProcess {
    pub base: String,
    stop: Option<mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl InProcess {
    pub fn start(config: ServeConfig) -> InProcess {
        let (addr_tx, addr_rx) = mpsc::channel();
        let (stop_tx, stop_rx) = mpsc::channel::<()>();
        let thread = std::thread::spawn(move || {
            let runtime = tokio::runtime::Runtime::new().unwrap();
            runtime.block_on(async move {
                let running = start(config, false).await.unwrap();
                addr_tx.send(running.addr).unwrap();
                let _ = tokio::task::spawn_blocking(move || stop_rx.recv()).await;
                running.stop().await.unwrap();
            });
        });
        let addr = addr_rx.recv_timeout(Duration::from_secs(30)).unwrap();
        InProcess {
            base: format!("http://{addr}"),
            stop: Some(stop_tx),
            thread: Some(thread),
        }
    }
}

impl Drop for InProcess {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
