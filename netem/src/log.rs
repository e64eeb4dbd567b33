//! Optional per-packet CSV log of the delay applied.
//!
//! Columns: `link,direction,seq,arrival_us,bytes,verdict,delay_us`. `arrival_us` is
//! time since the relay started; `verdict` is `deliver`, `duplicate` or a drop reason
//! (`loss`, `queue`, `outage`, `overflow`); `delay_us` is the scheduled release minus
//! arrival (empty for drops). Written by a background thread; if it cannot keep up,
//! rows are counted in `log_rows_dropped` of `GET /stats` instead of slowing the relay.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{
    Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError, sync_channel,
};
use std::time::Duration;

/// One row.
#[derive(Debug, Clone)]
pub struct LogRow {
    /// Link name.
    pub link: Arc<str>,
    /// `forward` or `reverse`.
    pub direction: &'static str,
    /// Per-direction sequence number.
    pub seq: u64,
    /// Arrival since relay start.
    pub arrival: Duration,
    /// Size.
    pub bytes: usize,
    /// Outcome.
    pub verdict: &'static str,
    /// Applied delay, if delivered.
    pub delay: Option<Duration>,
}

/// Handle to the log writer.
#[derive(Debug, Clone)]
pub struct PacketLog {
    tx: SyncSender<LogRow>,
    dropped: Arc<AtomicU64>,
}

impl PacketLog {
    /// Create (truncate) the file and start the writer thread.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut file = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(file, "link,direction,seq,arrival_us,bytes,verdict,delay_us")?;
        let (tx, rx) = sync_channel(1 << 16);
        std::thread::Builder::new()
            .name("netem-log".into())
            .spawn(move || write_loop(file, rx))?;
        Ok(Self {
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
        })
    }

    /// Queue a row without blocking.
    pub fn write(&self, row: LogRow) {
        if let Err(TrySendError::Full(_)) = self.tx.try_send(row) {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Rows lost because the writer fell behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }
}

fn write_row(file: &mut std::io::BufWriter<std::fs::File>, r: &LogRow) -> std::io::Result<()> {
    let delay = r
        .delay
        .map(|d| d.as_micros().to_string())
        .unwrap_or_default();
    writeln!(
        file,
        "{},{},{},{},{},{},{}",
        r.link,
        r.direction,
        r.seq,
        r.arrival.as_micros(),
        r.bytes,
        r.verdict,
        delay
    )
}

fn write_loop(mut file: std::io::BufWriter<std::fs::File>, rx: Receiver<LogRow>) {
    loop {
        let row = match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Disconnected) => break,
            Err(TryRecvError::Empty) => {
                // Idle: make what we have visible, then wait.
                if let Err(e) = file.flush() {
                    tracing::error!("packet log flush failed, log stopped: {e}");
                    return;
                }
                match rx.recv_timeout(Duration::from_millis(200)) {
                    Ok(r) => r,
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => break,
                }
            }
        };
        if let Err(e) = write_row(&mut file, &row) {
            tracing::error!("packet log write failed, log stopped: {e}");
            return;
        }
    }
    let _ = file.flush();
}
