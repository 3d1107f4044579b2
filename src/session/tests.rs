use super::nodes::Bus;
use super::*;
use crate::eval::{EvalArgs, EvalClock, Scenes};
use policy::config::PolicyConfig;
use policy::sampler::SamplerKind;
use sim::Task;

fn eval_args(clock: EvalClock) -> EvalArgs {
    EvalArgs {
        clock,
        ..EvalArgs::new(
            "ckpt".into(),
            SamplerKind::Cp1,
            Scenes {
                task: Task::LiftCube,
                episodes: 1,
                seed: 7,
            },
            "out".into(),
        )
    }
}

/// The argument after `flag` in `node`'s arguments.
fn flag<'a>(plan: &'a SessionPlan, node: &str, flag: &str) -> Option<&'a str> {
    let args = &plan.nodes.iter().find(|n| n.name == node)?.args;
    let i = args.iter().position(|a| a == flag)?;
    args.get(i + 1).map(String::as_str)
}

#[test]
fn a_lock_stepped_evaluation_waits_for_exactly_its_lock_stepped_nodes_and_the_operator() {
    let config = PolicyConfig::preset("lite").unwrap();
    let plan = evaluation(&eval_args(EvalClock::Sim), &config, 7600, vec![]);
    plan.validate().unwrap();
    assert!(plan.nodes[0].router && plan.nodes[0].name == "sim");
    let mut members: Vec<&str> = flag(&plan, "sim", "--lockstep")
        .unwrap()
        .split(',')
        .collect();
    members.sort();
    let mut expected: Vec<&str> = plan
        .nodes
        .iter()
        .filter(|n| n.lockstepped)
        .map(|n| n.name.as_str())
        .chain([EVAL_NODE])
        .collect();
    expected.sort();
    assert_eq!(members, expected);
    assert_eq!(
        members,
        ["arm", "base", "eval", "executor", "policy", "recorder"]
    );
    for node in plan.nodes.iter().filter(|n| n.lockstepped) {
        assert!(node.args.contains(&"--lockstep".to_string()), "{node:?}");
        assert_eq!(
            flag(&plan, &node.name, "--connect"),
            Some("tcp/127.0.0.1:7600")
        );
    }
    // The executor plays what the policy server waits between chunks.
    assert_eq!(flag(&plan, "executor", "--n-action-steps"), Some("8"));
    assert_eq!(flag(&plan, "policy", "--n-action-steps"), Some("8"));
    let size = config.observation.image_size;
    assert_eq!(
        flag(&plan, "sim", "--image-size"),
        Some(format!("{size}x{size}").as_str())
    );
}

#[test]
fn on_the_wall_clock_nothing_is_lock_stepped_and_split_hosts_put_the_policy_behind_the_link() {
    let config = PolicyConfig::preset("lite").unwrap();
    let mut args = eval_args(EvalClock::Real);
    args.hosts.policy_netns = Some("laptop".into());
    args.hosts.link_delay_ms = 50.0;
    let plan = evaluation(&args, &config, 7601, vec!["--insecure".into()]);
    plan.validate().unwrap();
    assert!(plan.nodes.iter().all(|n| !n.lockstepped));
    assert_eq!(flag(&plan, "sim", "--clock"), Some("real"));
    let in_laptop: Vec<&str> = plan
        .nodes
        .iter()
        .filter(|n| n.netns.as_deref() == Some("laptop"))
        .map(|n| n.name.as_str())
        .collect();
    assert_eq!(in_laptop, ["link", "policy"]);
    assert!(!plan.announced().contains(&"link"));
    assert_eq!(flag(&plan, "link", "--delay-ms"), Some("50"));
    assert!(plan
        .nodes
        .iter()
        .all(|n| n.args.contains(&"--insecure".to_string()) || n.name == "link"));
}

#[test]
fn a_plan_is_refused_without_its_router_first_or_with_a_name_twice() {
    let bus = Bus {
        port: 7602,
        security: vec![],
        lockstep: false,
    };
    let options = RobotOptions {
        task: Task::LiftCube,
        image_size: 84,
        n_action_steps: 14,
        blend_rows: 0,
        controller: "none".into(),
        also_listen: vec![],
        max_wall_s: None,
        lockstep: vec![],
    };
    let plan = robot(&bus, &options);
    plan.validate().unwrap();
    let mut swapped = plan.clone();
    swapped.nodes.swap(0, 1);
    assert!(swapped
        .validate()
        .unwrap_err()
        .to_string()
        .contains("router"));
    let mut twice = plan.clone();
    twice.nodes.push(plan.nodes[1].clone());
    assert!(twice
        .validate()
        .unwrap_err()
        .to_string()
        .contains("two nodes"));
    // As JSON and back, the same plan.
    let text = serde_json::to_string(&plan).unwrap();
    assert_eq!(serde_json::from_str::<SessionPlan>(&text).unwrap(), plan);
}

#[test]
fn the_policy_server_is_given_every_sampler_option_as_its_flags_spell_it() {
    use clap::ValueEnum;
    let config = PolicyConfig::preset("lite").unwrap();
    for sampler in SamplerKind::value_variants() {
        for initial in policy::sampler::InitialNoise::value_variants() {
            let mut args = eval_args(EvalClock::Sim);
            args.sampler = *sampler;
            args.initial = *initial;
            args.dtype = "f16".into();
            let plan = evaluation(&args, &config, 7603, vec![]);
            let spelled = |v: clap::builder::PossibleValue| v.get_name().to_string();
            assert_eq!(
                flag(&plan, "policy", "--sampler").map(String::from),
                sampler.to_possible_value().map(spelled)
            );
            assert_eq!(
                flag(&plan, "policy", "--initial").map(String::from),
                initial.to_possible_value().map(spelled)
            );
            assert_eq!(flag(&plan, "policy", "--dtype"), Some("f16"));
            assert_eq!(
                flag(&plan, "policy", "--prefix-rows"),
                None,
                "the checkpoint's own"
            );
        }
    }
    let mut args = eval_args(EvalClock::Real);
    args.prefix_rows = Some(0);
    let plan = evaluation(&args, &config, 7603, vec![]);
    assert_eq!(flag(&plan, "policy", "--prefix-rows"), Some("0"));
}
