//! Cooperative shutdown: one token that SIGINT / SIGTERM (or code) triggers and every
//! task of a node selects on.

use std::sync::Arc;

use tokio::sync::watch;

/// A cloneable shutdown token.
///
/// ```
/// # #[tokio::main(flavor = "current_thread")] async fn main() {
/// use agent_driver_runtime::shutdown::Shutdown;
/// let shutdown = Shutdown::new();
/// let waiter = shutdown.clone();
/// let task = tokio::spawn(async move { waiter.wait().await; "stopped" });
/// shutdown.trigger();
/// assert_eq!(task.await.unwrap(), "stopped");
/// assert!(shutdown.is_triggered());
/// # }
/// ```
#[derive(Clone, Debug)]
pub struct Shutdown {
    tx: Arc<watch::Sender<bool>>,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self::new()
    }
}

impl Shutdown {
    /// A token that is not triggered yet.
    pub fn new() -> Shutdown {
        Shutdown {
            tx: Arc::new(watch::channel(false).0),
        }
    }

    /// Asks everything holding this token to stop.
    pub fn trigger(&self) {
        self.tx.send_replace(true);
    }

    /// Whether [`Shutdown::trigger`] was called (or a signal arrived).
    pub fn is_triggered(&self) -> bool {
        *self.tx.borrow()
    }

    /// Resolves once shutdown is triggered (at once if it already was).
    pub async fn wait(&self) {
        let mut rx = self.tx.subscribe();
        // `wait_for` only fails if the sender is gone, which `self` prevents.
        let _ = rx.wait_for(|stopped| *stopped).await;
    }

    /// Runs `work` unless shutdown comes first: `Some(output)` when `work` finished,
    /// `None` when shutdown was triggered (before or during it). The one place the
    /// node loops' `select! { shutdown => break, ... }` lives.
    ///
    /// ```
    /// # #[tokio::main(flavor = "current_thread")] async fn main() {
    /// use agent_driver_runtime::shutdown::Shutdown;
    /// let shutdown = Shutdown::new();
    /// assert_eq!(shutdown.until(async { 7 }).await, Some(7));
    /// shutdown.trigger();
    /// assert_eq!(shutdown.until(std::future::pending::<()>()).await, None);
    /// # }
    /// ```
    pub async fn until<F: std::future::Future>(&self, work: F) -> Option<F::Output> {
        tokio::select! {
            _ = self.wait() => None,
            out = work => Some(out),
        }
    }

    /// Spawns a task that triggers this token on SIGINT (Ctrl-C) or SIGTERM. A second
    /// signal exits the process at once (status 130), for a node stuck in shutdown.
    /// Must be called inside a tokio runtime.
    pub fn install_signal_handlers(&self) {
        let token = self.clone();
        tokio::spawn(async move {
            wait_for_signal().await;
            tracing::info!("signal received, shutting down");
            token.trigger();
            wait_for_signal().await;
            tracing::warn!("second signal, exiting now");
            std::process::exit(130);
        });
    }
}

#[cfg(unix)]
async fn wait_for_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    match signal(SignalKind::terminate()) {
        Ok(mut term) => {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        }
        Err(e) => {
            tracing::warn!("cannot listen for SIGTERM ({e}); only Ctrl-C stops the node");
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

#[cfg(not(unix))]
async fn wait_for_signal() {
    let _ = tokio::signal::ctrl_c().await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[tokio::test]
    async fn wait_resolves_after_trigger_and_immediately_later() {
        let s = Shutdown::new();
        assert!(!s.is_triggered());
        let w = s.clone();
        let t = tokio::spawn(async move { w.wait().await });
        tokio::time::sleep(Duration::from_millis(10)).await;
        assert!(!t.is_finished());
        s.trigger();
        tokio::time::timeout(Duration::from_secs(5), t)
            .await
            .expect("waiter woke")
            .unwrap();
        tokio::time::timeout(Duration::from_secs(1), s.wait())
            .await
            .expect("already triggered resolves at once");
    }

    #[cfg(unix)]
    #[tokio::test]
    async fn sigterm_triggers_the_token() {
        // Registering a SIGTERM stream here first installs tokio's process-wide handler,
        // so the signal below can never take the default action (killing the tests).
        let _guard = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("SIGTERM handler");
        let s = Shutdown::new();
        s.install_signal_handlers();
        tokio::time::sleep(Duration::from_millis(50)).await;
        let status = std::process::Command::new("kill")
            .args(["-TERM", &std::process::id().to_string()])
            .status()
            .expect("kill runs");
        assert!(status.success());
        tokio::time::timeout(Duration::from_secs(5), s.wait())
            .await
            .expect("SIGTERM triggered shutdown");
    }
}
