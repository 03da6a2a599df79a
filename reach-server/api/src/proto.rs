//! The wire contract (`proto/reach/v1/reach.proto`, package `rlgp.reach.v1`): the generated
//! messages, the tonic server and client, the encoded descriptor set for reflection, and
//! conversions from the engine's types.

#[allow(
    missing_docs,
    unreachable_pub,
    missing_debug_implementations,
    rust_2018_idioms,
    clippy::all,
    clippy::pedantic,
    clippy::unwrap_used,
    rustdoc::all
)]
mod generated {
    tonic::include_proto!("rlgp.reach.v1");
}

pub use generated::*;

/// The encoded `FileDescriptorSet` of `reach.proto` (with source info), for gRPC reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/reach_descriptor.bin"));

// ----- conversions from the engine's types -----

impl Point3 {
    /// This point as nalgebra's, metres (world frame).
    pub fn to_point(&self) -> nalgebra::Point3<f64> {
        nalgebra::Point3::new(self.x, self.y, self.z)
    }
}

impl From<[f64; 3]> for Point3 {
    fn from(p: [f64; 3]) -> Point3 {
        Point3 {
            x: p[0],
            y: p[1],
            z: p[2],
        }
    }
}

impl From<nalgebra::Point3<f64>> for Point3 {
    fn from(p: nalgebra::Point3<f64>) -> Point3 {
        Point3 {
            x: p.x,
            y: p.y,
            z: p.z,
        }
    }
}

impl From<&Point3> for nalgebra::Point3<f64> {
    fn from(p: &Point3) -> nalgebra::Point3<f64> {
        p.to_point()
    }
}

/// `usize` to the wire's `uint64` (lossless on every supported platform).
fn u64_of(v: usize) -> u64 {
    u64::try_from(v).unwrap_or(u64::MAX)
}

impl From<&reach_core::params::GraphParams> for GraphParams {
    fn from(p: &reach_core::params::GraphParams) -> GraphParams {
        GraphParams {
            n_nodes: u64_of(p.n_nodes),
            k: u64_of(p.k),
            k_max: u64_of(p.k_max),
            k_step: u64_of(p.k_step),
            w_x: p.w_x,
            w_q: p.w_q,
            w_c: p.w_c,
            max_joint_step: p.max_joint_step,
            max_base_step: p.max_base_step,
            min_edge_steps: u64_of(p.min_edge_steps),
            ik_cost_threshold: p.ik_cost_threshold,
            max_replans: u64_of(p.max_replans),
            build_sigma: p.build_sigma,
            query_sigma: p.query_sigma,
            sigma_shrink: p.sigma_shrink,
            enhance_rounds: u64_of(p.enhance_rounds),
            enhance_samples: u64_of(p.enhance_samples),
            max_sample_factor: u64_of(p.max_sample_factor),
            seed: p.seed,
        }
    }
}

impl Workspace {
    /// The description of `ws`, with the graph's state (`built`, node and edge counts) given
    /// by the caller.
    pub fn describe(
        ws: &reach_core::workspace::Workspace,
        built: bool,
        node_count: usize,
        edge_count: usize,
    ) -> Workspace {
        let params = ws.params();
        Workspace {
            signature: ws.signature().to_string(),
            robot: ws.model().name().to_string(),
            joint_names: ws.model().joint_names().to_vec(),
            bounds_min: Some(params.bounds_min.into()),
            bounds_max: Some(params.bounds_max.into()),
            node_count: u64_of(node_count),
            edge_count: u64_of(edge_count),
            built,
            params: Some(params.into()),
            scene: ws.scene().name.clone(),
        }
    }
}

impl BuildProgress {
    /// An intermediate progress message (`done = false`, no counts yet).
    pub fn from_progress(p: &reach_core::graph::BuildProgress) -> BuildProgress {
        BuildProgress {
            validated: u64_of(p.validated),
            rejected: u64_of(p.rejected),
            target: u64_of(p.target),
            elapsed_s: p.elapsed.as_secs_f64(),
            done: false,
            node_count: 0,
            edge_count: 0,
        }
    }

    /// The final message of a build (`done = true`) from its report; `target` is `n_nodes`.
    pub fn finished(report: &reach_core::graph::BuildReport, target: usize) -> BuildProgress {
        BuildProgress {
            validated: u64_of(report.nodes),
            rejected: u64_of(report.rejected),
            target: u64_of(target),
            elapsed_s: report.elapsed.as_secs_f64(),
            done: true,
            node_count: u64_of(report.nodes),
            edge_count: u64_of(report.edges),
        }
    }
}

impl From<reach_core::graph::Repairs> for Repairs {
    fn from(r: reach_core::graph::Repairs) -> Repairs {
        Repairs {
            edges_checked: r.edges_checked,
            edges_removed: r.edges_removed,
            nodes_enhanced: r.nodes_enhanced,
            replans: r.replans,
        }
    }
}

impl From<reach_core::engine::PathResult> for QueryPathResponse {
    fn from(r: reach_core::engine::PathResult) -> QueryPathResponse {
        QueryPathResponse {
            path: r.path.into_iter().map(|q| Configuration { q }).collect(),
            cost: r.cost,
            from_library: r.from_library,
            positions: r.positions.into_iter().map(Point3::from).collect(),
            repairs: Some(r.repairs.into()),
        }
    }
}

impl FromIterator<reach_core::engine::HeuristicAnswer> for QueryHeuristicResponse {
    fn from_iter<I: IntoIterator<Item = reach_core::engine::HeuristicAnswer>>(
        answers: I,
    ) -> QueryHeuristicResponse {
        let mut out = QueryHeuristicResponse::default();
        for a in answers {
            out.costs.push(a.cost);
            out.reasons.push(a.reason);
            out.from_library.push(a.from_library);
            out.points_reachable.push(a.reachable);
        }
        out
    }
}

impl From<reach_core::graph::NodeOrigin> for NodeOrigin {
    fn from(o: reach_core::graph::NodeOrigin) -> NodeOrigin {
        match o {
            reach_core::graph::NodeOrigin::Sampled => NodeOrigin::Sampled,
            reach_core::graph::NodeOrigin::Enhanced => NodeOrigin::Enhanced,
            reach_core::graph::NodeOrigin::Endpoint => NodeOrigin::Endpoint,
        }
    }
}

impl From<reach_core::graph::Node> for Node {
    fn from(n: reach_core::graph::Node) -> Node {
        Node {
            id: n.id,
            position: Some(n.position.into()),
            q: n.q,
            ik_cost: n.ik_cost,
            origin: NodeOrigin::from(n.origin).into(),
        }
    }
}

impl Graph {
    /// The wire form of a snapshot of the graph of the workspace `signature`.
    pub fn from_snapshot(snap: reach_core::graph::GraphSnapshot, signature: &str) -> Graph {
        Graph {
            nodes: snap.nodes.into_iter().map(Node::from).collect(),
            edges: snap
                .edges
                .into_iter()
                .map(|(from_id, to_id, e)| Edge {
                    from_id,
                    to_id,
                    cost: e.cost,
                    checked: e.checked,
                })
                .collect(),
            removed_edges: snap
                .removed
                .into_iter()
                .map(|r| RemovedEdge {
                    from_id: r.from_id,
                    to_id: r.to_id,
                    reason: r.reason,
                })
                .collect(),
            workspace_signature: signature.to_string(),
            built: snap.built,
        }
    }
}

impl Graph {
    /// The snapshot a [`Graph`] from the wire describes, for tools that draw or compare a
    /// served graph (`next_id` is one past the largest node id; build time and counters are
    /// not on the wire and come back zero).
    ///
    /// # Errors
    /// What is malformed: a node without a position or with an unknown origin, or an edge
    /// naming a node the graph does not hold (removed edges may name removed nodes).
    pub fn into_snapshot(self) -> Result<reach_core::graph::GraphSnapshot, String> {
        use reach_core::graph;
        let mut nodes = Vec::with_capacity(self.nodes.len());
        for n in self.nodes {
            let position = n
                .position
                .as_ref()
                .ok_or_else(|| format!("graph node {} has no position", n.id))?;
            let origin = match NodeOrigin::try_from(n.origin) {
                Ok(NodeOrigin::Sampled) => graph::NodeOrigin::Sampled,
                Ok(NodeOrigin::Enhanced) => graph::NodeOrigin::Enhanced,
                Ok(NodeOrigin::Endpoint) => graph::NodeOrigin::Endpoint,
                _ => return Err(format!("graph node {} has origin {}", n.id, n.origin)),
            };
            nodes.push(graph::Node {
                id: n.id,
                position: [position.x, position.y, position.z],
                q: n.q,
                ik_cost: n.ik_cost,
                origin,
            });
        }
        let ids: std::collections::HashSet<u32> = nodes.iter().map(|n| n.id).collect();
        let mut edges = Vec::with_capacity(self.edges.len());
        for e in self.edges {
            if !ids.contains(&e.from_id) || !ids.contains(&e.to_id) {
                return Err(format!(
                    "graph edge {} - {} names a node the graph does not hold",
                    e.from_id, e.to_id
                ));
            }
            edges.push((
                e.from_id,
                e.to_id,
                graph::Edge {
                    cost: e.cost,
                    checked: e.checked,
                },
            ));
        }
        Ok(graph::GraphSnapshot {
            next_id: nodes.iter().map(|n| n.id + 1).max().unwrap_or(0),
            nodes,
            edges,
            removed: self
                .removed_edges
                .into_iter()
                .map(|r| graph::RemovedEdge {
                    from_id: r.from_id,
                    to_id: r.to_id,
                    reason: r.reason,
                })
                .collect(),
            built: self.built,
            build_seconds: 0.0,
            counters: graph::GraphCounters::default(),
        })
    }
}

impl From<reach_core::engine::LatencySummary> for LatencySummary {
    fn from(l: reach_core::engine::LatencySummary) -> LatencySummary {
        LatencySummary {
            count: l.count,
            p50_us: l.p50_us,
            p99_us: l.p99_us,
            max_us: l.max_us,
        }
    }
}

impl From<reach_core::engine::EngineStats> for Stats {
    fn from(s: reach_core::engine::EngineStats) -> Stats {
        Stats {
            queries: s.queries,
            library_hits: s.library_hits,
            failures: s.failures,
            edges_checked: s.graph.edges_checked,
            edges_removed: s.graph.edges_removed,
            nodes_enhanced: s.graph.nodes_enhanced,
            nodes_replaced: s.graph.nodes_replaced,
            nodes_removed: s.graph.nodes_removed,
            graph_queries: s.graph.queries,
            build_time_s: s.build_seconds,
            node_count: u64_of(s.nodes),
            edge_count: u64_of(s.edges),
            library_latency: Some(s.library_latency.into()),
            graph_latency: Some(s.graph_latency.into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message as _;

    #[test]
    fn descriptor_set_is_valid_for_reflection() {
        assert!(!FILE_DESCRIPTOR_SET.is_empty());
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(FILE_DESCRIPTOR_SET)
            .build_v1()
            .expect("reflection accepts the descriptor set");
    }

    #[test]
    fn a_graph_comes_back_from_the_wire_as_it_left() {
        use reach_core::graph;
        let node = |id: u32, origin| graph::Node {
            id,
            position: [id as f64, 0.5, 1.0],
            q: vec![0.1, 0.2, 0.3],
            ik_cost: 0.25,
            origin,
        };
        let snap = graph::GraphSnapshot {
            nodes: vec![
                node(0, graph::NodeOrigin::Sampled),
                node(4, graph::NodeOrigin::Enhanced),
                node(7, graph::NodeOrigin::Endpoint),
            ],
            edges: vec![(
                0,
                4,
                graph::Edge {
                    cost: 1.5,
                    checked: true,
                },
            )],
            removed: vec![graph::RemovedEdge {
                from_id: 4,
                to_id: 9,
                reason: "collision between a and b".to_string(),
            }],
            next_id: 8,
            built: true,
            build_seconds: 0.0,
            counters: graph::GraphCounters::default(),
        };
        let wire = Graph::from_snapshot(snap.clone(), "sig");
        let bytes = wire.encode_to_vec();
        let back = Graph::decode(bytes.as_slice())
            .unwrap()
            .into_snapshot()
            .unwrap();
        assert_eq!(back, snap);

        let mut bad = Graph::from_snapshot(snap, "sig");
        bad.edges[0].to_id = 5;
        let e = bad.into_snapshot().unwrap_err();
        assert!(
            e.contains("edge 0 - 5") && e.contains("does not hold"),
            "{e}"
        );
    }

    #[test]
    fn infinity_survives_the_wire() {
        let r = QueryHeuristicResponse {
            costs: vec![1.5, f64::INFINITY],
            reasons: vec![String::new(), "goal is unreachable: x".to_string()],
            from_library: vec![true, false],
            points_reachable: vec![true, false],
        };
        let back = QueryHeuristicResponse::decode(r.encode_to_vec().as_slice()).expect("decodes");
        assert_eq!(back, r);
        assert!(back.costs[1].is_infinite() && back.costs[1] > 0.0);
    }

    #[test]
    fn origins_map_to_named_values() {
        let n = Node::from(reach_core::graph::Node {
            id: 7,
            position: [1.0, 2.0, 3.0],
            q: vec![0.0; 4],
            ik_cost: 0.25,
            origin: reach_core::graph::NodeOrigin::Enhanced,
        });
        assert_eq!(n.origin(), NodeOrigin::Enhanced);
        assert_eq!(
            n.position,
            Some(Point3 {
                x: 1.0,
                y: 2.0,
                z: 3.0
            })
        );
    }
}
