//! Request/response over real Zenoh sessions on loopback: replies, refusals, undecodable requests, silence.

mod common;

use std::time::{Duration, Instant};

use bus::msg::tidybot_msgs::{SimEpisode, SimReset};
use bus::BusError;

/// Serves `key` on a thread until `requests` requests are handled: seed 0 is refused, others answered.
fn serve(
    node: bus::Node,
    key: String,
    requests: usize,
) -> std::thread::JoinHandle<Vec<Result<SimReset, String>>> {
    std::thread::spawn(move || {
        let service = node.service::<SimReset, SimEpisode>(&key).unwrap();
        let mut seen = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(20);
        while seen.len() < requests && Instant::now() < deadline {
            let Some(request) = service.try_next() else {
                std::thread::sleep(Duration::from_millis(2));
                continue;
            };
            seen.push(request.payload.clone());
            match request.payload.clone() {
                Ok(r) if r.seed == 0 => request.refuse("seed 0 is reserved").unwrap(),
                Ok(r) => request
                    .reply(&SimEpisode {
                        task: r.task,
                        seed: r.seed,
                        ..Default::default()
                    })
                    .unwrap(),
                Err(reason) => request.refuse(&format!("bad request: {reason}")).unwrap(),
            }
        }
        seen
    })
}

#[test]
fn services_reply_refuse_and_time_out() {
    let (server, client) = common::node_pair("server", "client");
    let key = server.keys().sim_reset();
    let handle = serve(server, key.clone(), 3);
    std::thread::sleep(Duration::from_millis(300));
    let timeout = Duration::from_secs(5);
    let request = |seed| SimReset {
        task: "lift_cube".into(),
        seed,
        ..Default::default()
    };
    let reply: SimEpisode = client.call(&key, &request(7), timeout).unwrap();
    assert_eq!((reply.task.as_str(), reply.seed), ("lift_cube", 7));
    match client.call::<_, SimEpisode>(&key, &request(0), timeout) {
        Err(BusError::Refused { reason, .. }) => assert!(reason.contains("reserved"), "{reason}"),
        other => panic!("expected a refusal, got {other:?}"),
    }
    // A payload of another type is refused with the reason, and the server keeps serving.
    let wrong = common::estop();
    match client.call::<_, SimEpisode>(&key, &wrong, timeout) {
        Err(BusError::Refused { reason, .. }) => {
            assert!(reason.starts_with("bad request"), "{reason}")
        }
        other => panic!("expected a refusal, got {other:?}"),
    }
    let seen = handle.join().unwrap();
    assert_eq!(seen.len(), 3);
    // Nobody serves this key: the call ends at its timeout with NoReply.
    let start = Instant::now();
    let err = client
        .call::<_, SimEpisode>(
            &client.keys().sim_judge(),
            &request(1),
            Duration::from_millis(300),
        )
        .unwrap_err();
    assert!(matches!(err, BusError::NoReply { .. }), "{err:?}");
    assert!(start.elapsed() < Duration::from_secs(3));
}
