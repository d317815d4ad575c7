//! Live fan-out of job events to this process's server-sent-event clients. The database
//! holds every event (so late and reconnecting clients read what they missed from there);
//! the hub only hands the clients that follow a job right now what was just stored.
//!
//! Two kinds of publisher: this process's own writers (the sink, a cancel, the rescuer),
//! with the row they have just stored; and, where other processes store events too
//! (PostgreSQL), [`super::relay`], with rows it read from the table because the listener
//! heard them announced. Either way what a follower gets is a stored row, and each channel
//! sends a job's events in increasing id order, each once. A follower never depends on the
//! hub for completeness: an id gap, a lag, a closed channel or [`Live::Reread`] send it
//! back to the database (`api::follow`).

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

impl From<super::db::EventRow> for JobEvent {
    fn from(r: super::db::EventRow) -> JobEvent {
        JobEvent {
            seq: r.seq,
            kind: r.kind,
            data: r.data,
        }
    }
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

/// What a follower receives.
#[derive(Debug, Clone)]
pub enum Live {
    /// A stored event.
    Event(JobEvent),
    /// Events may have been stored that this channel will not send (the listener was
    /// disconnected, or a relay read failed): read the table after the last one sent.
    Reread,
}

/// One followed job.
struct Channel {
    tx: broadcast::Sender<Live>,
    /// The highest event id sent on the channel: an event at or below it is not sent again.
    sent: i64,
    /// The relay's read of this job's rows, if one runs.
    relay: Relay,
}

#[derive(Clone, Copy)]
enum Relay {
    Idle,
    /// A read runs from after `floor`; `heard` is the highest id announced since it began.
    Reading {
        floor: i64,
        heard: i64,
    },
}

#[derive(Default)]
pub struct Hub {
    channels: Mutex<HashMap<String, Channel>>,
}

impl Hub {
    pub fn subscribe(&self, job_id: &str) -> broadcast::Receiver<Live> {
        let mut map = self.channels.lock().expect("hub lock");
        map.entry(job_id.to_string())
            .or_insert_with(|| Channel {
                tx: broadcast::channel(1024).0,
                sent: 0,
                relay: Relay::Idle,
            })
            .tx
            .subscribe()
    }

    /// Forgets a job's channel once nobody follows it (called when a follower leaves).
    pub fn release_if_unused(&self, job_id: &str) {
        let mut map = self.channels.lock().expect("hub lock");
        if map.get(job_id).is_some_and(|c| c.tx.receiver_count() == 0) {
            map.remove(job_id);
        }
    }

    /// Sends a stored event to the job's followers, unless the channel has sent it (or a
    /// later one) already.
    pub fn publish(&self, job_id: &str, event: JobEvent) {
        let mut map = self.channels.lock().expect("hub lock");
        let terminal = event.is_terminal();
        if let Some(c) = map.get_mut(job_id) {
            if event.seq > c.sent {
                c.sent = event.seq;
                let _ = c.tx.send(Live::Event(event));
            }
        }
        if terminal {
            // Followers read the terminal event from their receivers or the database.
            map.remove(job_id);
        }
    }

    /// Tells every follower of `job_id` to read the table ([`Live::Reread`]).
    pub fn reread(&self, job_id: &str) {
        let mut map = self.channels.lock().expect("hub lock");
        if let Some(c) = map.get_mut(job_id) {
            c.relay = Relay::Idle;
            let _ = c.tx.send(Live::Reread);
        }
    }

    /// [`Hub::reread`] for every followed job.
    pub fn reread_all(&self) {
        let map = self.channels.lock().expect("hub lock");
        for c in map.values() {
            let _ = c.tx.send(Live::Reread);
        }
    }

    /// The relay heard that event `seq` of `job_id` is stored. `Some(after)`: read the
    /// job's rows after `after` and publish them, then ask [`Hub::read_done`]. `None`: nobody
    /// here follows the job, the channel has sent it already, or a read runs (it will read
    /// again).
    pub fn heard(&self, job_id: &str, seq: i64) -> Option<i64> {
        let mut map = self.channels.lock().expect("hub lock");
        let c = map.get_mut(job_id)?;
        if seq <= c.sent {
            return None;
        }
        if let Relay::Reading { heard, .. } = &mut c.relay {
            *heard = (*heard).max(seq);
            return None;
        }
        // Events before `seq` that the channel has not sent were announced before its
        // followers came, and they read those from the table themselves.
        let floor = c.sent.max(seq - 1);
        c.relay = Relay::Reading { floor, heard: 0 };
        Some(floor)
    }

    /// The relay published what its read found. `Some(after)`: an event announced since
    /// it began is still unsent, read again after `after`; `None`: done.
    pub fn read_done(&self, job_id: &str) -> Option<i64> {
        let mut map = self.channels.lock().expect("hub lock");
        let c = map.get_mut(job_id)?;
        match c.relay {
            Relay::Reading { floor, heard } if heard > c.sent => {
                let floor = floor.max(c.sent);
                c.relay = Relay::Reading { floor, heard: 0 };
                Some(floor)
            }
            _ => {
                c.relay = Relay::Idle;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(seq: i64) -> JobEvent {
        JobEvent {
            seq,
            kind: "progress".into(),
            data: "{}".into(),
        }
    }

    fn seqs(rx: &mut broadcast::Receiver<Live>) -> Vec<i64> {
        let mut out = Vec::new();
        while let Ok(live) = rx.try_recv() {
            out.push(match live {
                Live::Event(e) => e.seq,
                Live::Reread => -1,
            });
        }
        out
    }

    #[test]
    fn a_channel_sends_each_event_once_in_increasing_order() {
        let hub = Hub::default();
        let mut rx = hub.subscribe("j");
        for seq in [1, 2, 2, 1, 4, 3, 5] {
            hub.publish("j", event(seq));
        }
        assert_eq!(seqs(&mut rx), [1, 2, 4, 5]);
    }

    #[test]
    fn the_relay_reads_once_per_announcement_it_has_not_sent() {
        let hub = Hub::default();
        assert_eq!(hub.heard("j", 3), None, "nobody follows j");
        let _rx = hub.subscribe("j");
        hub.publish("j", event(1));
        assert_eq!(hub.heard("j", 1), None, "sent already");
        assert_eq!(hub.heard("j", 3), Some(2), "read after 2");
        assert_eq!(hub.heard("j", 4), None, "a read runs");
        hub.publish("j", event(3));
        assert_eq!(hub.read_done("j"), Some(3), "4 was announced meanwhile");
        hub.publish("j", event(4));
        assert_eq!(hub.read_done("j"), None);
        assert_eq!(hub.heard("j", 5), Some(4));
        hub.reread("j");
        assert_eq!(
            hub.heard("j", 5),
            Some(4),
            "a failed read leaves no read running"
        );
    }

    #[test]
    fn the_terminal_event_closes_the_channel() {
        let hub = Hub::default();
        let mut rx = hub.subscribe("j");
        hub.publish(
            "j",
            JobEvent {
                seq: 1,
                kind: "state".into(),
                data: r#"{"state":"succeeded"}"#.into(),
            },
        );
        assert!(matches!(rx.try_recv(), Ok(Live::Event(_))));
        assert!(matches!(
            rx.try_recv(),
            Err(broadcast::error::TryRecvError::Closed)
        ));
        assert_eq!(hub.heard("j", 2), None);
    }
}
