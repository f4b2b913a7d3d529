//! The six `rcl_interfaces` parameter services (`~/list_parameters`, `~/get_parameters`,
//! `~/set_parameters`, `~/set_parameters_atomically`, `~/describe_parameters`,
//! `~/get_parameter_types`) and `/parameter_events`, served from [`Params`].
//!
//! ros2-client has its own parameter services, but hard-wires the Fast DDS service
//! mapping; these use the node's mapping, so `ros2 param` works on either RMW.

use agent_driver_interfaces::rcl_interfaces::{msg as m, srv};
use agent_driver_interfaces::topics;

use crate::{
    error::NodeError,
    node::{RosNode, RosServiceServer},
    params::{ParamDescriptor, Params, Range},
    qos,
    value::{ParamType, ParamValue},
};

/// `ParamValue` to the wire type.
pub fn to_wire(v: &ParamValue) -> m::ParameterValue {
    let mut w = m::ParameterValue {
        r#type: v.param_type().code(),
        ..Default::default()
    };
    match v {
        ParamValue::NotSet => {}
        ParamValue::Bool(b) => w.bool_value = *b,
        ParamValue::Integer(i) => w.integer_value = *i,
        ParamValue::Double(d) => w.double_value = *d,
        ParamValue::String(s) => w.string_value = s.clone(),
        ParamValue::ByteArray(a) => w.byte_array_value = a.clone(),
        ParamValue::BoolArray(a) => w.bool_array_value = a.clone(),
        ParamValue::IntegerArray(a) => w.integer_array_value = a.clone(),
        ParamValue::DoubleArray(a) => w.double_array_value = a.clone(),
        ParamValue::StringArray(a) => w.string_array_value = a.clone(),
    }
    w
}

/// The wire type to `ParamValue`; unknown type codes become `NotSet`.
pub fn from_wire(w: &m::ParameterValue) -> ParamValue {
    match ParamType::from_code(w.r#type) {
        None | Some(ParamType::NotSet) => ParamValue::NotSet,
        Some(ParamType::Bool) => ParamValue::Bool(w.bool_value),
        Some(ParamType::Integer) => ParamValue::Integer(w.integer_value),
        Some(ParamType::Double) => ParamValue::Double(w.double_value),
        Some(ParamType::String) => ParamValue::String(w.string_value.clone()),
        Some(ParamType::ByteArray) => ParamValue::ByteArray(w.byte_array_value.clone()),
        Some(ParamType::BoolArray) => ParamValue::BoolArray(w.bool_array_value.clone()),
        Some(ParamType::IntegerArray) => ParamValue::IntegerArray(w.integer_array_value.clone()),
        Some(ParamType::DoubleArray) => ParamValue::DoubleArray(w.double_array_value.clone()),
        Some(ParamType::StringArray) => ParamValue::StringArray(w.string_array_value.clone()),
    }
}

/// A descriptor to the wire type.
pub fn descriptor_to_wire(d: &ParamDescriptor) -> m::ParameterDescriptor {
    let mut w = m::ParameterDescriptor {
        name: d.name.clone(),
        r#type: d.ptype.code(),
        description: d.description.clone(),
        additional_constraints: d.additional_constraints.clone(),
        read_only: d.read_only,
        dynamic_typing: false,
        ..Default::default()
    };
    match &d.range {
        Some(Range::Integer { from, to, step }) => w.integer_range.push(m::IntegerRange {
            from_value: *from,
            to_value: *to,
            step: *step,
        }),
        Some(Range::Double { from, to, step }) => {
            w.floating_point_range.push(m::FloatingPointRange {
                from_value: *from,
                to_value: *to,
                step: *step,
            })
        }
        None => {}
    }
    w
}

/// Answers `ListParameters`.
pub fn list(params: &Params, req: &srv::ListParametersRequest) -> srv::ListParametersResponse {
    let (names, prefixes) = params.list(&req.prefixes, req.depth);
    srv::ListParametersResponse {
        result: m::ListParametersResult { names, prefixes },
    }
}

/// Answers `GetParameters`; undeclared names get a `NOT_SET` value.
pub fn get(params: &Params, req: &srv::GetParametersRequest) -> srv::GetParametersResponse {
    srv::GetParametersResponse {
        values: req
            .names
            .iter()
            .map(|n| to_wire(&params.value(n).unwrap_or(ParamValue::NotSet)))
            .collect(),
    }
}

/// Answers `GetParameterTypes`.
pub fn get_types(
    params: &Params,
    req: &srv::GetParameterTypesRequest,
) -> srv::GetParameterTypesResponse {
    srv::GetParameterTypesResponse {
        types: req
            .names
            .iter()
            .map(|n| params.param_type(n).code())
            .collect(),
    }
}

/// Answers `DescribeParameters`; undeclared names get a descriptor of type `NOT_SET`.
pub fn describe(
    params: &Params,
    req: &srv::DescribeParametersRequest,
) -> srv::DescribeParametersResponse {
    srv::DescribeParametersResponse {
        descriptors: req
            .names
            .iter()
            .map(|n| match params.describe(n) {
                Some(d) => descriptor_to_wire(&d),
                None => m::ParameterDescriptor {
                    name: n.clone(),
                    ..Default::default()
                },
            })
            .collect(),
    }
}

/// Answers `SetParameters` (each parameter on its own); also returns the parameters
/// that changed, for `/parameter_events`.
pub fn set(
    params: &Params,
    req: &srv::SetParametersRequest,
) -> (srv::SetParametersResponse, Vec<m::Parameter>) {
    let mut changed = Vec::new();
    let results = req
        .parameters
        .iter()
        .map(|p| match params.set(&p.name, from_wire(&p.value)) {
            Ok(()) => {
                changed.push(stored(params, &p.name));
                m::SetParametersResult {
                    successful: true,
                    reason: String::new(),
                }
            }
            Err(e) => m::SetParametersResult {
                successful: false,
                reason: e.to_string(),
            },
        })
        .collect();
    (srv::SetParametersResponse { results }, changed)
}

/// Answers `SetParametersAtomically` (all or none).
pub fn set_atomically(
    params: &Params,
    req: &srv::SetParametersAtomicallyRequest,
) -> (srv::SetParametersAtomicallyResponse, Vec<m::Parameter>) {
    let values = req
        .parameters
        .iter()
        .map(|p| (p.name.clone(), from_wire(&p.value)))
        .collect();
    match params.set_atomically(values) {
        Ok(()) => (
            srv::SetParametersAtomicallyResponse {
                result: m::SetParametersResult {
                    successful: true,
                    reason: String::new(),
                },
            },
            req.parameters
                .iter()
                .map(|p| stored(params, &p.name))
                .collect(),
        ),
        Err(e) => (
            srv::SetParametersAtomicallyResponse {
                result: m::SetParametersResult {
                    successful: false,
                    reason: e.to_string(),
                },
            },
            Vec::new(),
        ),
    }
}

fn stored(params: &Params, name: &str) -> m::Parameter {
    m::Parameter {
        name: name.to_owned(),
        value: to_wire(&params.value(name).unwrap_or_default()),
    }
}

/// Creates the servers and the event publisher and spawns the task answering them.
pub(crate) fn start(node: &RosNode) -> Result<(), NodeError> {
    let servers = Servers {
        list: node.service_server_with_qos::<srv::ListParameters>(
            "~/list_parameters",
            qos::parameters(),
        )?,
        get: node
            .service_server_with_qos::<srv::GetParameters>("~/get_parameters", qos::parameters())?,
        get_types: node.service_server_with_qos::<srv::GetParameterTypes>(
            "~/get_parameter_types",
            qos::parameters(),
        )?,
        set: node
            .service_server_with_qos::<srv::SetParameters>("~/set_parameters", qos::parameters())?,
        set_atomically: node.service_server_with_qos::<srv::SetParametersAtomically>(
            "~/set_parameters_atomically",
            qos::parameters(),
        )?,
        describe: node.service_server_with_qos::<srv::DescribeParameters>(
            "~/describe_parameters",
            qos::parameters(),
        )?,
    };
    // Raw, so that this task does not keep the node alive.
    let events = node
        .publisher::<m::ParameterEvent>(topics::PARAMETER_EVENTS, qos::parameter_events())?
        .into_raw();
    let params = node.params().clone();
    let fqn = node.fully_qualified_name();
    let stopped = node.stopped();
    // A clock source that does not keep the node alive.
    let weak = node.downgrade();
    let ctx = node.context().clone();
    tokio::spawn(async move {
        // Locals drop in reverse order: servers and writer before the participant.
        let _ctx = ctx;
        let events = events;
        let servers = servers;
        tokio::pin!(stopped);
        let publish_changes = |changed: Vec<m::Parameter>| {
            if changed.is_empty() {
                return;
            }
            let stamp = weak
                .upgrade()
                .map(|n| n.now())
                .unwrap_or_else(|| crate::node::time_from_nanos(crate::node::system_nanos()));
            let ev = m::ParameterEvent {
                stamp,
                node: fqn.clone(),
                changed_parameters: changed,
                ..Default::default()
            };
            if let Err(e) = events.publish(ev) {
                tracing::warn!("cannot publish /parameter_events: {e}");
            }
        };
        loop {
            tokio::select! {
                _ = &mut stopped => break,
                r = servers.list.next_request() => reply(&servers.list, r, |q| list(&params, &q)).await,
                r = servers.get.next_request() => reply(&servers.get, r, |q| get(&params, &q)).await,
                r = servers.get_types.next_request() => reply(&servers.get_types, r, |q| get_types(&params, &q)).await,
                r = servers.describe.next_request() => reply(&servers.describe, r, |q| describe(&params, &q)).await,
                r = servers.set.next_request() => {
                    let mut changed = Vec::new();
                    reply(&servers.set, r, |q| { let (resp, c) = set(&params, &q); changed = c; resp }).await;
                    publish_changes(changed);
                }
                r = servers.set_atomically.next_request() => {
                    let mut changed = Vec::new();
                    reply(&servers.set_atomically, r, |q| { let (resp, c) = set_atomically(&params, &q); changed = c; resp }).await;
                    publish_changes(changed);
                }
            }
        }
    });
    Ok(())
}

struct Servers {
    list: RosServiceServer<srv::ListParameters>,
    get: RosServiceServer<srv::GetParameters>,
    get_types: RosServiceServer<srv::GetParameterTypes>,
    set: RosServiceServer<srv::SetParameters>,
    set_atomically: RosServiceServer<srv::SetParametersAtomically>,
    describe: RosServiceServer<srv::DescribeParameters>,
}

async fn reply<S: agent_driver_interfaces::RosService>(
    server: &RosServiceServer<S>,
    request: Result<(crate::node::RequestId, S::Request), crate::error::ServeError>,
    answer: impl FnOnce(S::Request) -> S::Response,
) {
    match request {
        Ok((id, req)) => {
            tracing::debug!(service = server.service(), "parameter request {req:?}");
            if let Err(e) = server.respond(id, answer(req)).await {
                tracing::warn!("{e}");
            }
        }
        Err(e) => tracing::warn!("{e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::{ParamSchema, ParamSpec};
    use std::collections::BTreeMap;

    fn params() -> Params {
        Params::new(
            ParamSchema::new()
                .param(ParamSpec::new("alpha", 0.5).range_f64(0.0, 1.0))
                .param(ParamSpec::new("names", vec!["a".to_owned()]))
                .param(ParamSpec::new("n", 3_i64).range_i64(0, 9).read_only()),
            &BTreeMap::new(),
        )
        .unwrap()
    }

    #[test]
    fn values_round_trip_through_the_wire_type() {
        for v in [
            ParamValue::NotSet,
            ParamValue::Bool(true),
            ParamValue::Integer(-4),
            ParamValue::Double(2.5),
            ParamValue::String("s".into()),
            ParamValue::ByteArray(vec![1, 2]),
            ParamValue::BoolArray(vec![false]),
            ParamValue::IntegerArray(vec![7]),
            ParamValue::DoubleArray(vec![0.5]),
            ParamValue::StringArray(vec!["x".into()]),
        ] {
            let w = to_wire(&v);
            assert_eq!(w.r#type, v.param_type().code());
            assert_eq!(from_wire(&w), v);
        }
        let w = m::ParameterValue {
            r#type: 42,
            ..Default::default()
        };
        assert_eq!(from_wire(&w), ParamValue::NotSet);
    }

    #[test]
    fn requests_are_answered_like_rclcpp() {
        let p = params();
        let r = get(
            &p,
            &srv::GetParametersRequest {
                names: vec!["alpha".into(), "nope".into()],
            },
        );
        assert_eq!(r.values[0].double_value, 0.5);
        assert_eq!(r.values[1].r#type, 0);
        let t = get_types(
            &p,
            &srv::GetParameterTypesRequest {
                names: vec!["names".into(), "nope".into()],
            },
        );
        assert_eq!(t.types, [9, 0]);
        let d = describe(
            &p,
            &srv::DescribeParametersRequest {
                names: vec!["alpha".into(), "n".into()],
            },
        );
        assert_eq!(d.descriptors[0].floating_point_range[0].to_value, 1.0);
        assert!(d.descriptors[1].read_only);
        assert_eq!(d.descriptors[1].integer_range[0].to_value, 9);
        let l = list(
            &p,
            &srv::ListParametersRequest {
                prefixes: vec![],
                depth: 0,
            },
        );
        assert_eq!(l.result.names, ["alpha", "n", "names"]);
    }

    #[test]
    fn sets_report_per_parameter_results_with_reasons() {
        let p = params();
        let param = |name: &str, v: ParamValue| m::Parameter {
            name: name.into(),
            value: to_wire(&v),
        };
        let (r, changed) = set(
            &p,
            &srv::SetParametersRequest {
                parameters: vec![
                    param("alpha", ParamValue::Double(0.75)),
                    param("alpha", ParamValue::String("x".into())),
                    param("n", ParamValue::Integer(1)),
                    param("nope", ParamValue::Integer(1)),
                ],
            },
        );
        let ok: Vec<bool> = r.results.iter().map(|r| r.successful).collect();
        assert_eq!(ok, [true, false, false, false]);
        assert!(r.results[1].reason.contains("expected double"));
        assert!(r.results[2].reason.contains("read-only"));
        assert!(r.results[3].reason.contains("not declared"));
        assert_eq!(changed.len(), 1);
        assert_eq!(p.get::<f64>("alpha").unwrap(), 0.75);
        let (r, changed) = set_atomically(
            &p,
            &srv::SetParametersAtomicallyRequest {
                parameters: vec![
                    param("alpha", ParamValue::Double(0.1)),
                    param("alpha", ParamValue::Double(7.0)),
                ],
            },
        );
        assert!(!r.result.successful);
        assert!(
            r.result.reason.contains("out of range"),
            "{}",
            r.result.reason
        );
        assert!(changed.is_empty());
        assert_eq!(p.get::<f64>("alpha").unwrap(), 0.75);
    }
}
