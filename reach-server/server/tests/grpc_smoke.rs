//! End-to-end smoke test of the `reach-server` binary over gRPC: start it on 127.0.0.1:0, read
//! the `listening on` line, and call every RPC with the generated client, plus health and
//! reflection (`--reflection`). Then SIGTERM (exit 0) and a restart on the same database (graph
//! and library restored; without the flag, no reflection). Every step is bounded in time; the child is killed even when a step fails.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{Server, health, p3};
use reach_api::proto::reachability_client::ReachabilityClient;
use reach_api::proto::{
    BuildGraphRequest, GetGraphRequest, GetStatsRequest, GetWorkspaceRequest, PointPair,
    QueryHeuristicRequest, QueryPathRequest,
};
use reach_server::service::{MAX_HEURISTIC_PAIRS, SERVICE_NAME};
use tonic::Code;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;

/// Bound of the whole test.
const TEST_TIMEOUT: Duration = Duration::from_secs(240);

fn scenario(dir: &Path) -> PathBuf {
    let robot = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../robots/pr2");
    let text = format!(
        "robot = {robot:?}\nname = \"smoke\"\n\n[[box]]\nname = \"table\"\nkind = \"table\"\n\
         size = [0.8, 1.2, 0.05]\nposition = [1.5, 0.0, 0.7]\n\n[graph]\nn_nodes = 40\n",
        robot = robot.display().to_string()
    );
    let path = dir.join("smoke.toml");
    std::fs::write(&path, text).expect("write the scenario");
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_smoke() {
    tokio::time::timeout(TEST_TIMEOUT, smoke())
        .await
        .expect("the smoke test finishes in time");
}

async fn smoke() {
    let dir = tempfile::tempdir().expect("a temp dir");
    let scenario = scenario(dir.path());
    let db = dir.path().join("db");

    let mut server = Server::start(&scenario, &db, &["--no-build", "--reflection"]);
    let channel = server.channel().await;
    let mut client = ReachabilityClient::new(channel.clone());

    // Before the build: NOT_SERVING, queries refused, workspace described.
    assert_eq!(
        health(&channel, SERVICE_NAME).await,
        ServingStatus::NotServing
    );
    assert_eq!(health(&channel, "").await, ServingStatus::NotServing);
    let ws = client
        .get_workspace(GetWorkspaceRequest {})
        .await
        .expect("GetWorkspace")
        .into_inner();
    assert_eq!(ws.signature.len(), 64);
    assert_eq!(ws.robot, "pr2");
    assert_eq!(ws.joint_names[..3], ["base_x", "base_y", "base_yaw"]);
    assert!(!ws.built);
    assert_eq!(ws.params.as_ref().map(|p| p.n_nodes), Some(40));
    let lo = ws.bounds_min.expect("bounds_min");
    let hi = ws.bounds_max.expect("bounds_max");
    assert!(lo.x < hi.x && lo.y < hi.y && lo.z < hi.z);
    let centre = [
        (lo.x + hi.x) / 2.0,
        (lo.y + hi.y) / 2.0,
        (lo.z + hi.z) / 2.0,
    ];
    let early = client
        .query_path(QueryPathRequest {
            workspace_signature: String::new(),
            start: p3(centre),
            goal: p3(centre),
            start_configuration: None,
            goal_configuration: None,
        })
        .await
        .expect_err("not built yet");
    assert_eq!(early.code(), Code::FailedPrecondition);
    assert_eq!(early.message(), "graph not built: call BuildGraph");

    // BuildGraph streams progress and ends with done = true.
    let mut stream = client
        .build_graph(BuildGraphRequest {
            workspace_signature: ws.signature.clone(),
        })
        .await
        .expect("BuildGraph")
        .into_inner();
    let mut messages = Vec::new();
    while let Some(m) = stream.message().await.expect("a progress message") {
        messages.push(m);
    }
    let last = messages.last().expect("at least one message");
    assert!(
        last.done && last.node_count == 40 && last.edge_count > 0,
        "{last:?}"
    );
    assert!(messages[..messages.len() - 1].iter().all(|m| !m.done));
    assert!(messages.len() >= 2, "progress before done: {messages:?}");
    // Idempotent: one done message at once.
    let again: Vec<_> = {
        let mut s = client
            .build_graph(BuildGraphRequest::default())
            .await
            .expect("BuildGraph again")
            .into_inner();
        let mut v = Vec::new();
        while let Some(m) = s.message().await.expect("a message") {
            v.push(m);
        }
        v
    };
    assert_eq!(again.len(), 1);
    assert!(again[0].done && again[0].node_count == 40);
    assert_eq!(health(&channel, SERVICE_NAME).await, ServingStatus::Serving);
    assert_eq!(health(&channel, "").await, ServingStatus::Serving);

    let ws = client
        .get_workspace(GetWorkspaceRequest {})
        .await
        .expect("GetWorkspace")
        .into_inner();
    assert!(ws.built && ws.node_count == 40 && ws.edge_count > 0);

    // Two graph nodes are reachable points: query between them, twice.
    let graph = client
        .get_graph(GetGraphRequest::default())
        .await
        .expect("GetGraph")
        .into_inner();
    assert_eq!(graph.nodes.len(), 40);
    assert_eq!(graph.workspace_signature, ws.signature);
    // The graph repairs itself lazily, so a node may turn out unconnectable (NOT_FOUND): try a
    // few pairs until one has a path.
    let mut found = None;
    let mut not_found = 0;
    'pairs: for i in 0..graph.nodes.len() / 2 {
        for j in (graph.nodes.len() / 2..graph.nodes.len()).rev() {
            let ask = QueryPathRequest {
                workspace_signature: ws.signature.clone(),
                start: graph.nodes[i].position,
                goal: graph.nodes[j].position,
                start_configuration: None,
                goal_configuration: None,
            };
            match client.query_path(ask.clone()).await {
                Ok(r) => {
                    found = Some((ask, r.into_inner()));
                    break 'pairs;
                }
                Err(e) if e.code() == Code::NotFound && not_found < 10 => not_found += 1,
                Err(e) => panic!("QueryPath: {e:?}"),
            }
        }
    }
    let (ask, first) = found.expect("a pair of nodes with a path");
    let (a, b) = (ask.start, ask.goal);
    assert!(!first.from_library);
    assert!(first.path.len() >= 2 && first.path.len() == first.positions.len());
    assert!(first.path.iter().all(|c| c.q.len() == ws.joint_names.len()));
    assert!(first.cost.is_finite() && first.cost > 0.0);
    let second = client
        .query_path(ask.clone())
        .await
        .expect("QueryPath again")
        .into_inner();
    assert!(second.from_library);
    assert_eq!(second.cost, first.cost);
    assert_eq!(second.repairs.map(|r| r.edges_checked), Some(0));

    // Heuristic: a reachable pair, and one whose goal is inside the table.
    let h = client
        .query_heuristic(QueryHeuristicRequest {
            workspace_signature: String::new(),
            pairs: vec![
                PointPair { start: a, goal: b },
                PointPair {
                    start: a,
                    goal: p3([1.5, 0.0, 0.7]),
                },
            ],
        })
        .await
        .expect("QueryHeuristic")
        .into_inner();
    assert_eq!(
        (h.costs.len(), h.reasons.len(), h.from_library.len()),
        (2, 2, 2)
    );
    assert_eq!(h.costs[0], first.cost);
    assert!(h.reasons[0].is_empty() && h.from_library[0]);
    assert!(h.costs[1].is_infinite() && h.costs[1] > 0.0, "{h:?}");
    assert!(!h.reasons[1].is_empty());
    assert_eq!(
        h.points_reachable,
        [true, false],
        "the second goal cannot be reached at all"
    );

    // Bad requests.
    let nan = client
        .query_path(QueryPathRequest {
            workspace_signature: String::new(),
            start: p3([f64::NAN, 0.0, 1.0]),
            goal: b,
            ..Default::default()
        })
        .await
        .expect_err("NaN start");
    assert_eq!(nan.code(), Code::InvalidArgument);
    assert!(nan.message().starts_with("start"), "{}", nan.message());
    let missing = client
        .query_path(QueryPathRequest {
            workspace_signature: String::new(),
            start: a,
            goal: None,
            ..Default::default()
        })
        .await
        .expect_err("missing goal");
    assert_eq!(missing.code(), Code::InvalidArgument);
    assert_eq!(missing.message(), "goal is required");
    let outside = client
        .query_heuristic(QueryHeuristicRequest {
            workspace_signature: String::new(),
            pairs: vec![PointPair { start: a, goal: b }; 4]
                .into_iter()
                .chain([PointPair {
                    start: a,
                    goal: p3([hi.x + 1.0, 0.0, 1.0]),
                }])
                .collect(),
        })
        .await
        .expect_err("goal outside the box");
    assert_eq!(outside.code(), Code::InvalidArgument);
    assert!(
        outside.message().contains("pairs[4].goal"),
        "{}",
        outside.message()
    );
    let mismatch = client
        .query_path(QueryPathRequest {
            workspace_signature: "0".repeat(64),
            ..ask.clone()
        })
        .await
        .expect_err("signature mismatch");
    assert_eq!(mismatch.code(), Code::FailedPrecondition);
    assert!(
        mismatch.message().contains(&ws.signature),
        "{}",
        mismatch.message()
    );
    let too_many = client
        .query_heuristic(QueryHeuristicRequest {
            workspace_signature: String::new(),
            pairs: vec![PointPair { start: a, goal: b }; MAX_HEURISTIC_PAIRS + 1],
        })
        .await
        .expect_err("too many pairs");
    assert_eq!(too_many.code(), Code::InvalidArgument);
    assert_eq!(
        too_many.message(),
        "at most 100000 pairs per request, got 100001: split the request"
    );
    let mut late = tonic::Request::new(QueryHeuristicRequest {
        workspace_signature: String::new(),
        pairs: vec![PointPair { start: a, goal: b }],
    });
    late.set_timeout(Duration::from_nanos(1));
    let late = client.query_heuristic(late).await.expect_err("deadline");
    // Ours (DEADLINE_EXCEEDED) or tonic's own timer (CANCELLED), whichever fires first.
    assert!(
        matches!(late.code(), Code::DeadlineExceeded | Code::Cancelled),
        "{late:?}"
    );

    let stats = client
        .get_stats(GetStatsRequest {})
        .await
        .expect("GetStats")
        .into_inner();
    assert!(stats.queries >= 4 && stats.library_hits >= 2, "{stats:?}");
    // Queries add their endpoints and detour nodes: compare with the graph as it is now.
    let now = client
        .get_graph(GetGraphRequest::default())
        .await
        .expect("GetGraph")
        .into_inner();
    assert_eq!(stats.node_count, now.nodes.len() as u64);
    assert_eq!(stats.edge_count, now.edges.len() as u64);
    assert!(now.nodes.len() > graph.nodes.len());
    assert!(stats.graph_latency.map(|l| l.count) >= Some(1));

    reflection_lists_the_services(&channel).await;

    // SIGTERM: clean exit 0.
    drop(client);
    drop(channel);
    let status = server.terminate();
    assert!(status.success(), "exit status {status:?}");

    // Restart on the same database: graph restored (SERVING at once), answer from the library.
    let server = Server::start(&scenario, &db, &[]);
    let channel = server.channel().await;
    let mut client = ReachabilityClient::new(channel.clone());
    assert_eq!(health(&channel, SERVICE_NAME).await, ServingStatus::Serving);
    let again = client
        .query_path(ask)
        .await
        .expect("QueryPath after restart")
        .into_inner();
    assert!(again.from_library);
    assert_eq!(again.cost, first.cost);
    reflection_is_off(&channel).await;
}

/// Without `--reflection` the reflection service is not there: UNIMPLEMENTED.
async fn reflection_is_off(channel: &Channel) {
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;

    let mut r = ServerReflectionClient::new(channel.clone());
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let refused = match r
        .server_reflection_info(tokio_stream::iter([request]))
        .await
    {
        Err(status) => status,
        Ok(stream) => stream
            .into_inner()
            .message()
            .await
            .expect_err("no reflection without --reflection"),
    };
    assert_eq!(refused.code(), tonic::Code::Unimplemented, "{refused:?}");
}

async fn reflection_lists_the_services(channel: &Channel) {
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let mut r = ServerReflectionClient::new(channel.clone());
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = r
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .expect("reflection answers")
        .into_inner();
    let response = responses
        .message()
        .await
        .expect("a reflection response")
        .expect("one message");
    let Some(MessageResponse::ListServicesResponse(list)) = response.message_response else {
        panic!("unexpected reflection response {response:?}");
    };
    let names: Vec<_> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&SERVICE_NAME), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");
}
