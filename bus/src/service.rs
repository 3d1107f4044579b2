//! Request/response over Zenoh queryables (`sim/reset`, `sim/judge`, `.../config`): typed CDR both ways, the
//! server polled from its own loop (never from Zenoh's threads), the caller always bounded by a timeout.

use std::marker::PhantomData;
use std::time::Duration;

use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{Query, QueryTarget, Queryable, Reply};
use zenoh::Wait;

use crate::cdr;
use crate::error::BusError;
use crate::msg::Message;
use crate::pubsub::encoding_of;

/// A served key: requests of type `Req`, replies of type `Rep`.
pub struct Service<Req: Message, Rep: Message> {
    key: String,
    queryable: Queryable<FifoChannelHandler<Query>>,
    _types: PhantomData<fn(Req) -> Rep>,
}

/// One incoming request. Answer it with [`Request::reply`] or [`Request::refuse`]; dropping it unanswered makes
/// the caller time out.
pub struct Request<Req, Rep: Message> {
    query: Query,
    /// The key the service is declared on: the reply's, also to a query on a wildcard.
    served: String,
    /// The decoded request, or why it does not decode (an empty payload decodes as `Req::default()`).
    pub payload: Result<Req, String>,
    _reply: PhantomData<fn() -> Rep>,
}

impl<Req: Message + Default, Rep: Message> Service<Req, Rep> {
    pub(crate) fn declare(session: &zenoh::Session, key: &str) -> Result<Self, BusError> {
        let queryable = session
            .declare_queryable(key.to_string())
            .wait()
            .map_err(|e| BusError::zenoh("declare queryable", key, e))?;
        Ok(Self {
            key: key.to_string(),
            queryable,
            _types: PhantomData,
        })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// The next pending request, if any (non-blocking).
    pub fn try_next(&self) -> Option<Request<Req, Rep>> {
        let query = self.queryable.try_recv().ok().flatten()?;
        let payload = match query.payload() {
            None => Ok(Req::default()),
            Some(bytes) if bytes.is_empty() => Ok(Req::default()),
            Some(bytes) => cdr::decode::<Req>(&bytes.to_bytes()).map_err(|e| e.to_string()),
        };
        Some(Request {
            query,
            served: self.key.clone(),
            payload,
            _reply: PhantomData,
        })
    }
}

impl<Req, Rep: Message> Request<Req, Rep> {
    pub fn reply(self, reply: &Rep) -> Result<(), BusError> {
        let bytes = cdr::encode(reply)?;
        self.query
            .reply(self.served.clone(), bytes)
            .encoding(encoding_of::<Rep>())
            .wait()
            .map_err(|e| BusError::zenoh("reply", &self.served, e))
    }

    /// Answers with an error the caller sees as [`BusError::Refused`].
    pub fn refuse(self, reason: &str) -> Result<(), BusError> {
        let key = self.query.key_expr().as_str().to_string();
        self.query
            .reply_err(reason.to_string())
            .wait()
            .map_err(|e| BusError::zenoh("reply", &key, e))
    }
}

/// Calls the service on `key` and waits at most `timeout` for its reply.
pub fn call<Req: Message, Rep: Message>(
    session: &zenoh::Session,
    key: &str,
    request: &Req,
    timeout: Duration,
) -> Result<Rep, BusError> {
    let replies = ask(session, key, request, timeout, QueryTarget::BestMatching)?;
    let no_reply = || BusError::NoReply {
        key: key.to_string(),
        timeout_ms: timeout.as_millis(),
    };
    // Zenoh ends the reply stream at the timeout, so this wait is bounded too.
    let reply = replies.recv().map_err(|_| no_reply())?;
    decode_reply(reply, key)
}

/// Sends the query; its replies come on the returned channel, which Zenoh closes at the timeout.
fn ask<Req: Message>(
    session: &zenoh::Session,
    key: &str,
    request: &Req,
    timeout: Duration,
    target: QueryTarget,
) -> Result<FifoChannelHandler<Reply>, BusError> {
    session
        .get(key.to_string())
        .payload(cdr::encode(request)?)
        .encoding(encoding_of::<Req>())
        .target(target)
        // Each answer counts, also where several come from one key.
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(timeout)
        .wait()
        .map_err(|e| BusError::zenoh("get", key, e))
}

/// A reply's message, or why there is none: it does not decode, or the service refused the request.
fn decode_reply<Rep: Message>(reply: Reply, key: &str) -> Result<Rep, BusError> {
    match reply.into_result() {
        Ok(sample) => {
            cdr::decode::<Rep>(&sample.payload().to_bytes()).map_err(|e| BusError::BadReply {
                key: sample.key_expr().to_string(),
                reason: e.to_string(),
            })
        }
        Err(err) => Err(BusError::Refused {
            key: key.to_string(),
            reason: err
                .payload()
                .try_to_string()
                .map(|s| s.to_string())
                .unwrap_or_else(|_| "(binary error payload)".to_string()),
        }),
    }
}

/// One answer to [`call_all`]: the key it came from, and its reply.
pub type Answer<Rep> = (String, Result<Rep, BusError>);

/// Asks every service matching `key` (a wildcard: `<robot>/estop/state/*`) and gathers what they answer
/// within `timeout`: one (the answering key, its reply) per answer, each decoded or refused on its own.
pub fn call_all<Req: Message, Rep: Message>(
    session: &zenoh::Session,
    key: &str,
    request: &Req,
    timeout: Duration,
) -> Result<Vec<Answer<Rep>>, BusError> {
    let replies = ask(session, key, request, timeout, QueryTarget::All)?;
    let mut answers = Vec::new();
    // Zenoh ends the reply stream once every answer is in or at the timeout.
    while let Ok(reply) = replies.recv() {
        let from = match reply.result() {
            Ok(sample) => sample.key_expr().to_string(),
            Err(_) => key.to_string(),
        };
        answers.push((from, decode_reply(reply, key)));
    }
    Ok(answers)
}
