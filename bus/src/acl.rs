//! The router's access control, generated from one role table (`docs/spec/stack.md` section 7) and the identities
//! of the robot's PKI, for zenoh's own `access_control` (default deny, subjects matched by the common name
//! of their TLS certificate).
//!
//! What is restricted is what moves the robot or the episode: which identity may *publish* (put) on
//! which key, and which may *call* (query) or *answer* (reply) which service. Declaring subscribers,
//! queryables and liveliness tokens, and receiving what one subscribed to, is open to every authenticated
//! identity: reading is not the hazard, and zenoh needs those declarations to route at all. Each identity
//! may publish its own status only (`<robot>/status/<name>`), and a controller its own commands only
//! (`<robot>/{base,arm}/cmd/<name>`, or those of whom it speaks for, [`SPEAKS_FOR`]): so the key a daemon
//! reads a command from names its sender as the router authenticated it.

use std::collections::BTreeMap;

use serde_json::{json, Value};

use crate::keys::{KeyError, Keys};
use crate::pki::Role;
use crate::ros2::Ros2;

/// Identities that send commands in another's name: the executor plays the policy server's chunks on the
/// robot, so its commands are the policy's (`source: policy`, on `<robot>/{base,arm}/cmd/policy`).
pub const SPEAKS_FOR: [(&str, &str); 1] = [("executor", "policy")];

/// Whether a role's identities send base and arm commands (each on its own keys).
pub fn drives(role: Role) -> bool {
    matches!(role, Role::Controller | Role::Station)
}

/// The keys (below `<robot>/`) a role may publish on, besides its own commands where it [`drives`].
pub fn publishes(role: Role) -> &'static [&'static str] {
    // Every lock-stepped node answers the simulator's ticks on sim/ack; anyone may engage the e-stop
    // (`estop`), operators alone reset it (`estop/reset`).
    match role {
        Role::Operator => &["episode/event", "estop", "estop/reset", "sim/ack"],
        Role::Controller => &["policy/chunk", "estop", "sim/ack"],
        Role::Driver => &[
            "hw/base/state",
            "hw/arm/state",
            // A ROS 2 driver's (ros2_kortex in `/<robot>/hw/arm`) joint_state_broadcaster.
            "hw/arm/joint_states",
            "camera/*/image",
            "sim/clock",
            "estop",
        ],
        Role::Daemon => &[
            "hw/base/cmd",
            "hw/arm/cmd",
            // The arm daemon's ROS 2 driver: ros2_control's trajectory controllers.
            "hw/arm/*/joint_trajectory",
            "base/state",
            "arm/state",
            "estop",
            "sim/ack",
        ],
        Role::Viewer => &["estop", "sim/ack"],
        Role::Station => &["episode/event", "estop", "estop/reset", "sim/ack"],
    }
}

/// The services (below `<robot>/`) a role may call, and those it may answer.
///
/// Anyone may ask who holds the e-stop engaged (`estop/state/*`); each identity answers for itself only
/// (see [`access_control`]).
pub fn calls_and_answers(role: Role) -> (&'static [&'static str], &'static [&'static str]) {
    match role {
        Role::Operator | Role::Station => (
            &["sim/reset", "sim/judge", "policy/info", "estop/state/*"],
            &[],
        ),
        Role::Controller => (&["policy/info", "estop/state/*"], &["policy/info"]),
        Role::Driver => (&["estop/state/*"], &["sim/reset", "sim/judge"]),
        Role::Daemon | Role::Viewer => (&["policy/info", "estop/state/*"], &[]),
    }
}

fn rule(id: &str, messages: &[&str], flows: &[&str], keys: Vec<String>) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": flows,
        "permission": "allow",
        "key_exprs": keys,
    })
}

fn role_name(role: Role) -> String {
    format!("{role:?}").to_lowercase()
}

/// The `access_control` section for a router of the robot of `keys` whose clients are `identities` (whose
/// names are key elements: `pki` issues no other). In ROS 2 mode (`ros2`) topics travel on rmw_zenoh's data
/// keys, so each publishing grant covers its key's type and hash too; services stay on our keys.
pub fn access_control(
    keys: &Keys,
    identities: &BTreeMap<String, Role>,
    ros2: Option<Ros2>,
) -> Result<Value, KeyError> {
    let robot = keys.robot();
    // Where samples on our key `key` travel (the type and hash of a ROS 2 data key are two elements).
    let topic = |key: String| -> String {
        match ros2 {
            Some(r) => format!("{}/{key}/*/*", r.domain),
            None => key,
        }
    };
    let under = |keys: &[&str]| -> Vec<String> {
        keys.iter().map(|k| topic(format!("{robot}/{k}"))).collect()
    };
    let mut everything = vec![format!("{robot}/**")];
    let mut declarable = everything.clone();
    if let Some(r) = ros2 {
        everything.push(format!("{}/{robot}/**", r.domain));
        declarable = everything.clone();
        declarable.push(crate::ros2::graph::graph_key(r.domain));
    }
    let mut rules = vec![
        rule(
            "declare",
            &[
                "declare_subscriber",
                "declare_queryable",
                "liveliness_token",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            &["ingress", "egress"],
            declarable,
        ),
        rule(
            "receive",
            &["put", "delete", "query", "reply"],
            &["egress"],
            everything,
        ),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let roles: std::collections::BTreeSet<Role> = identities.values().copied().collect();
    for role in roles {
        let name = role_name(role);
        let (calls, answers) = calls_and_answers(role);
        let mut role_rules = Vec::new();
        let services = |keys: &[&str]| -> Vec<String> {
            keys.iter().map(|k| format!("{robot}/{k}")).collect()
        };
        let granted: [(&str, &[&str], Vec<String>); 3] = [
            ("publish", &["put", "delete"], under(publishes(role))),
            ("call", &["query"], services(calls)),
            ("answer", &["reply"], services(answers)),
        ];
        for (what, messages, keys) in granted {
            if keys.is_empty() {
                continue;
            }
            let id = format!("{name}-{what}");
            rules.push(rule(&id, messages, &["ingress"], keys));
            role_rules.push(id);
        }
        let members: Vec<&String> = identities
            .iter()
            .filter(|(_, r)| **r == role)
            .map(|(n, _)| n)
            .collect();
        subjects.push(json!({ "id": format!("role-{name}"), "cert_common_names": members }));
        role_rules.extend(["declare".to_string(), "receive".to_string()]);
        policies.push(json!({ "rules": role_rules, "subjects": [format!("role-{name}")] }));
    }
    for (name, role) in identities {
        let id = format!("own-status-{name}");
        rules.push(rule(
            &id,
            &["put"],
            &["ingress"],
            vec![topic(format!("{robot}/status/{name}"))],
        ));
        let mut own = vec![id];
        let id = format!("own-estop-state-{name}");
        rules.push(rule(
            &id,
            &["reply"],
            &["ingress"],
            vec![keys.estop_state(name)?],
        ));
        own.push(id);
        if drives(*role) {
            let id = format!("own-commands-{name}");
            let sources = std::iter::once(name.as_str()).chain(
                SPEAKS_FOR
                    .iter()
                    .filter(|(who, _)| who == name)
                    .map(|(_, whom)| *whom),
            );
            let mut commands = Vec::new();
            for source in sources {
                commands.extend([
                    topic(keys.base_cmd_from(source)?),
                    topic(keys.arm_cmd_from(source)?),
                ]);
            }
            rules.push(rule(&id, &["put"], &["ingress"], commands));
            own.push(id);
        }
        subjects.push(json!({ "id": format!("identity-{name}"), "cert_common_names": [name] }));
        policies.push(json!({ "rules": own, "subjects": [format!("identity-{name}")] }));
    }
    Ok(json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_controllers_publish_commands_and_only_operators_run_episodes() {
        for role in [
            Role::Operator,
            Role::Controller,
            Role::Driver,
            Role::Daemon,
            Role::Viewer,
            Role::Station,
        ] {
            let p = publishes(role);
            let operates = matches!(role, Role::Operator | Role::Station);
            assert!(
                !p.iter().any(|k| k.contains("cmd") && !k.starts_with("hw/")),
                "{role:?}"
            );
            assert_eq!(p.contains(&"episode/event"), operates, "{role:?}");
            assert_eq!(p.contains(&"hw/arm/cmd"), role == Role::Daemon, "{role:?}");
            assert!(p.contains(&"estop"), "{role:?} may engage the e-stop");
            assert_eq!(p.contains(&"estop/reset"), operates, "{role:?}");
        }
        let ids = BTreeMap::from([
            ("policy".to_string(), Role::Controller),
            ("executor".to_string(), Role::Controller),
            ("viewer".to_string(), Role::Viewer),
        ]);
        let acl = access_control(&Keys::default(), &ids, None).unwrap();
        assert_eq!(acl["default_permission"], "deny");
        let own_commands = |name: &str| -> Vec<String> {
            let rules = acl["rules"].as_array().unwrap();
            let rule = rules
                .iter()
                .find(|r| r["id"] == format!("own-commands-{name}"));
            rule.map(|r| serde_json::from_value(r["key_exprs"].clone()).unwrap())
                .unwrap_or_default()
        };
        assert_eq!(
            own_commands("policy"),
            ["tidybot/base/cmd/policy", "tidybot/arm/cmd/policy"]
        );
        assert!(own_commands("executor").contains(&"tidybot/arm/cmd/policy".to_string()));
        assert!(own_commands("viewer").is_empty());
        // It parses as zenoh's own configuration.
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &acl.to_string())
            .unwrap();
    }

    #[test]
    fn in_ros_2_mode_topics_are_granted_on_their_data_keys_and_services_on_ours() {
        let ids = BTreeMap::from([
            ("teleop".to_string(), Role::Station),
            ("sim".to_string(), Role::Driver),
        ]);
        let acl = access_control(&Keys::default(), &ids, Some(Ros2 { domain: 3 })).unwrap();
        let keys_of = |id: &str| -> Vec<String> {
            let rules = acl["rules"].as_array().unwrap();
            let rule = rules.iter().find(|r| r["id"] == id).unwrap();
            serde_json::from_value(rule["key_exprs"].clone()).unwrap()
        };
        assert!(
            keys_of("own-commands-teleop").contains(&"3/tidybot/arm/cmd/teleop/*/*".to_string())
        );
        assert_eq!(keys_of("own-status-sim"), ["3/tidybot/status/sim/*/*"]);
        assert!(keys_of("driver-publish").contains(&"3/tidybot/camera/*/image/*/*".to_string()));
        assert!(keys_of("driver-answer").contains(&"tidybot/sim/reset".to_string()));
        assert!(keys_of("declare").contains(&"@ros2_lv/3/**".to_string()));
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &acl.to_string())
            .unwrap();
    }
}
