//! Single-use tickets: how the page opens an address a browser fetches by itself (a report in
//! a frame or a new tab, the WebSocket) without the token in that address. The page asks for
//! a ticket with its token in the `Authorization` header (`POST /api/v1/tickets`); the ticket
//! names one path, opens it once (read-only: the WebSocket then sends `auth` with the token),
//! and expires after [`TICKET_LIFETIME`]. An address seen in the developer tools or the
//! history is then spent.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A ticket is used at once by the page that asked for it; a minute covers a slow report.
pub const TICKET_LIFETIME: Duration = Duration::from_secs(60);

/// Tickets outstanding at most: a page asks for one per report and per reconnect, so this
/// is only reached by a client asking in a loop; the oldest are dropped then.
const MAX_OUTSTANDING: usize = 256;

/// The paths a ticket may open: the reads a browser makes by address (the stream, the reports,
/// the downloads), never the API's writes.
pub fn ticket_may_open(path: &str) -> bool {
    if path == "/api/v1/stream" {
        return true;
    }
    let opens = |prefix: &str, suffix: &str| {
        path.strip_prefix(prefix)
            .and_then(|rest| rest.strip_suffix(suffix))
            .is_some_and(|id| !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()))
    };
    ["/api/v1/sessions/", "/api/v1/assessments/"]
        .into_iter()
        .any(|prefix| {
            ["/report", "/ticks.csv", "/ticks.c3d"]
                .into_iter()
                .any(|suffix| opens(prefix, suffix))
        })
}

/// The outstanding tickets: ticket → (the one path it opens, when it was issued).
#[derive(Default)]
pub struct Tickets {
    issued: Mutex<HashMap<String, (String, Instant)>>,
}

impl Tickets {
    /// A new ticket for `path` (checked by the caller with [`ticket_may_open`]): 128 random
    /// bits from the operating system's generator, as hex.
    pub fn issue(&self, path: &str, now: Instant) -> String {
        let bytes: [u8; 16] = rand::random();
        let ticket: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        let mut issued = self.issued.lock().unwrap_or_else(|e| e.into_inner());
        issued.retain(|_, (_, at)| now.duration_since(*at) < TICKET_LIFETIME);
        if issued.len() >= MAX_OUTSTANDING {
            if let Some(oldest) = issued
                .iter()
                .min_by_key(|(_, (_, at))| *at)
                .map(|(t, _)| t.clone())
            {
                issued.remove(&oldest);
            }
        }
        issued.insert(ticket.clone(), (path.to_string(), now));
        ticket
    }

    /// Spends `ticket` on `path`: true when it was issued for this path and has not expired.
    /// A ticket presented on another path is spent too (it was shown where it should not be).
    pub fn redeem(&self, ticket: &str, path: &str, now: Instant) -> bool {
        let mut issued = self.issued.lock().unwrap_or_else(|e| e.into_inner());
        match issued.remove(ticket) {
            Some((for_path, at)) => for_path == path && now.duration_since(at) < TICKET_LIFETIME,
            None => false,
        }
    }
}

/// The query's `ticket=…`, if any.
pub fn presented_ticket(query: Option<&str>) -> Option<&str> {
    query?.split('&').find_map(|kv| kv.strip_prefix("ticket="))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ticket_opens_its_path_once() {
        let tickets = Tickets::default();
        let now = Instant::now();
        let t = tickets.issue("/api/v1/sessions/3/report", now);
        assert_eq!(t.len(), 32);
        assert!(!tickets.redeem(&t, "/api/v1/sessions/4/report", now));
        // spent by the wrong path
        assert!(!tickets.redeem(&t, "/api/v1/sessions/3/report", now));
        let t = tickets.issue("/api/v1/sessions/3/report", now);
        assert!(tickets.redeem(&t, "/api/v1/sessions/3/report", now));
        assert!(!tickets.redeem(&t, "/api/v1/sessions/3/report", now));
        assert!(!tickets.redeem("not-issued", "/api/v1/stream", now));
    }

    #[test]
    fn a_ticket_expires() {
        let tickets = Tickets::default();
        let now = Instant::now();
        let t = tickets.issue("/api/v1/stream", now);
        assert!(!tickets.redeem(&t, "/api/v1/stream", now + TICKET_LIFETIME));
        let t = tickets.issue("/api/v1/stream", now);
        assert!(tickets.redeem(
            &t,
            "/api/v1/stream",
            now + TICKET_LIFETIME - Duration::from_secs(1)
        ));
    }

    #[test]
    fn two_tickets_differ_and_the_outstanding_are_bounded() {
        let tickets = Tickets::default();
        let now = Instant::now();
        let first = tickets.issue("/api/v1/stream", now);
        let second = tickets.issue("/api/v1/stream", now + Duration::from_millis(1));
        assert_ne!(first, second);
        for i in 0..MAX_OUTSTANDING as u64 {
            tickets.issue("/api/v1/stream", now + Duration::from_millis(2 + i));
        }
        assert!(tickets.issued.lock().unwrap().len() <= MAX_OUTSTANDING);
        assert!(!tickets.redeem(&first, "/api/v1/stream", now));
    }

    #[test]
    fn only_reports_and_the_stream_take_tickets() {
        assert!(ticket_may_open("/api/v1/stream"));
        assert!(ticket_may_open("/api/v1/sessions/12/report"));
        assert!(ticket_may_open("/api/v1/assessments/7/report"));
        assert!(ticket_may_open("/api/v1/sessions/12/ticks.csv"));
        assert!(ticket_may_open("/api/v1/assessments/7/ticks.c3d"));
        assert!(!ticket_may_open("/api/v1/sessions/12/ticks.json"));
        assert!(!ticket_may_open("/api/v1/sessions/x/ticks.csv"));
        assert!(!ticket_may_open("/api/v1/subjects"));
        assert!(!ticket_may_open("/api/v1/sessions/12/series"));
        assert!(!ticket_may_open("/api/v1/sessions//report"));
        assert!(!ticket_may_open("/api/v1/sessions/1/2/report"));
        assert!(!ticket_may_open("/api/v1/tickets"));
    }
}
