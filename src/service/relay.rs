//! Other nodes' job events for this node's followers (cluster mode, PostgreSQL).
//!
//! Every stored event is announced on commit as `<job id>:<seq>` (`NOTIFY cssm_events`);
//! the node's one listener ([`super::db::Db::listen`]) hands each announcement to
//! [`Relay::heard`]. For a job someone here follows, the relay reads the rows after the last
//! one the job's hub channel sent from the table, once for all its followers, and publishes
//! them in order; announcements that arrive while it reads make it read again. It never uses
//! an announcement's payload as data, only as the reason to read. When the listener was
//! disconnected ([`Relay::reconnected`]) or a read fails, every follower concerned reads the
//! table itself ([`super::hub::Live::Reread`]); `api::follow` also re-reads when nothing
//! came for [`super::api::SAFETY_POLL`].
//!
//! On SQLite nothing here runs: the one process publishes every event it stores.

use std::sync::Arc;

use super::db::Db;
use super::hub::{Hub, JobEvent};

#[derive(Clone)]
pub struct Relay {
    db: Db,
    hub: Arc<Hub>,
}

impl Relay {
    pub fn new(db: Db, hub: Arc<Hub>) -> Relay {
        Relay { db, hub }
    }

    /// Event `seq` of `job` is stored: if it is one this node's followers still need, read
    /// it (and what came with it) from the table, on a task of its own.
    pub fn heard(&self, job: &str, seq: i64) {
        if let Some(after) = self.hub.heard(job, seq) {
            tokio::spawn(self.clone().read(job.to_string(), after));
        }
    }

    /// The listener listens again after a lost connection: what was announced meanwhile
    /// was not heard, so every follower reads the table.
    pub fn reconnected(&self) {
        self.hub.reread_all();
    }

    async fn read(self, job: String, mut after: i64) {
        loop {
            match self.db.events_after(&job, after).await {
                Ok(rows) => {
                    for r in rows {
                        self.hub.publish(&job, JobEvent::from(r));
                    }
                }
                Err(e) => {
                    tracing::warn!(job = %job, error = %e, "cannot read the job's new events; its followers read them themselves");
                    self.hub.reread(&job);
                    return;
                }
            }
            match self.hub.read_done(&job) {
                Some(next) => after = next,
                None => return,
            }
        }
    }
}
