//! A router's own metrics: zenoh's statistics (its `stats` feature) as OpenMetrics text in the router's admin
//! space (`@/<zid>/router/metrics`), per peer session, each series labelled with the peer's zid, the common
//! name of the certificate it authenticated with and whether it has disconnected. Read here, and split into
//! samples and labels for what is made of them: the refusals (`crate::refusals`) and who is connected
//! (`crate::hub`). The admin space answers only the router's own session.

use std::collections::BTreeMap;
use std::time::Duration;

use zenoh::Wait;

use crate::error::BusError;

/// The identity a peer without a certificate name is counted under.
pub(crate) const UNNAMED: &str = "(no certificate name)";

/// The router's metrics (OpenMetrics text) from its own admin space, per transport, with those of
/// sessions that have ended.
pub(crate) fn read_metrics(session: &zenoh::Session) -> Result<String, BusError> {
    let key = format!("@/{}/router/metrics", session.info().zid().wait());
    let selector = format!(
        "{key}?compression=false;descriptors=false;disconnected=true;per_link=false;per_key=false"
    );
    let replies = session
        .get(selector)
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(|e| BusError::zenoh("get", &key, e))?;
    let reply = replies.recv().map_err(|_| BusError::NoReply {
        key: key.clone(),
        timeout_ms: 2000,
    })?;
    let sample = reply.into_result().map_err(|e| BusError::Refused {
        key: key.clone(),
        reason: format!("{e:?}"),
    })?;
    let text = sample
        .payload()
        .try_to_string()
        .map_err(|e| BusError::BadReply {
            key: key.clone(),
            reason: e.to_string(),
        })?;
    Ok(text.into_owned())
}

/// `name{labels} value [timestamp]` -> (name, labels, value); a sample without labels has none.
pub(crate) fn split_sample(line: &str) -> Option<(&str, &str, &str)> {
    let (name, rest) = match line.find('{') {
        Some(open) => {
            let close = line.rfind('}')?;
            (&line[..open], (&line[open + 1..close], &line[close + 1..]))
        }
        None => {
            let (name, rest) = line.split_once(' ')?;
            (name, ("", rest))
        }
    };
    let (labels, rest) = rest;
    let value = rest.split_whitespace().next()?;
    Some((name, labels, value))
}

/// `a="x",b="y \"quoted\""` -> {a: x, b: y "quoted"}.
pub(crate) fn parse_labels(labels: &str) -> BTreeMap<String, String> {
    let mut parsed = BTreeMap::new();
    let mut rest = labels;
    while let Some(eq) = rest.find("=\"") {
        let name = rest[..eq].trim_start_matches(',').trim().to_string();
        let mut value = String::new();
        let mut chars = rest[eq + 2..].char_indices();
        let mut end = None;
        while let Some((i, c)) = chars.next() {
            match c {
                '\\' => {
                    if let Some((_, escaped)) = chars.next() {
                        value.push(if escaped == 'n' { '\n' } else { escaped });
                    }
                }
                '"' => {
                    end = Some(eq + 2 + i + 1);
                    break;
                }
                c => value.push(c),
            }
        }
        parsed.insert(name, value);
        match end {
            Some(end) => rest = &rest[end..],
            None => break,
        }
    }
    parsed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_labels_and_garbage_lines_are_read_safely() {
        let labels = parse_labels(r#"a="x",b="y \"q\" , z",c="""#);
        assert_eq!(labels["a"], "x");
        assert_eq!(labels["b"], r#"y "q" , z"#);
        assert_eq!(labels["c"], "");
        assert_eq!(
            split_sample("m{a=\"1\"} 5 123"),
            Some(("m", "a=\"1\"", "5"))
        );
        assert_eq!(split_sample("m 5"), Some(("m", "", "5")));
        for garbage in ["", "{", "x{a=\"1\"", "nospace"] {
            assert_eq!(split_sample(garbage), None, "{garbage}");
        }
        assert_eq!(parse_labels(r#"a="unterminated"#)["a"], "unterminated");
    }
}
