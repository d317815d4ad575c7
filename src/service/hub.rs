//! Live fan-out of job events to server-sent-event clients. The database holds every event
//! (so late and reconnecting clients read what they missed from there); the hub only wakes
//! the clients that are following a job right now.

use std::collections::HashMap;
use std::sync::Mutex;

use tokio::sync::broadcast;

/// One stored event: its id within the job, its SSE event name and its JSON data.
#[derive(Debug, Clone)]
pub struct JobEvent {
    pub seq: i64,
    pub kind: String,
    pub data: String,
}

impl JobEvent {
    /// The last event a job emits: a `state` event naming a terminal state.
    pub fn is_terminal(&self) -> bool {
        self.kind == "state"
            && serde_json::from_str::<serde_json::Value>(&self.data)
                .ok()
                .and_then(|v| {
                    v.get("state")
                        .and_then(|s| s.as_str())
                        .map(|s| matches!(s, "succeeded" | "failed" | "cancelled"))
                })
                .unwrap_or(false)
    }
}

#[derive(Default)]
pub struct Hub {
    channels: Mutex<HashMap<String, broadcast::Sender<JobEvent>>>,
}

impl Hub {
    pub fn subscribe(&self, job_id: &str) -> broadcast::Receiver<JobEvent> {
        let mut map = self.channels.lock().expect("hub lock");
        map.entry(job_id.to_string())
            .or_insert_with(|| broadcast::channel(1024).0)
            .subscribe()
    }

    /// Forgets a job's channel once nobody follows it (called when a follower leaves).
    pub fn release_if_unused(&self, job_id: &str) {
        let mut map = self.channels.lock().expect("hub lock");
        if map.get(job_id).is_some_and(|tx| tx.receiver_count() == 0) {
            map.remove(job_id);
        }
    }

    pub fn publish(&self, job_id: &str, event: JobEvent) {
        let mut map = self.channels.lock().expect("hub lock");
        let terminal = event.is_terminal();
        if let Some(tx) = map.get(job_id) {
            let _ = tx.send(event);
        }
        if terminal {
            // Followers read the terminal event from their receivers or the database.
            map.remove(job_id);
        }
    }
}
