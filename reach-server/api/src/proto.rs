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

// Conversions destructure what they convert in full (no `..`): a field added to a core type
// does not compile until the wire says what becomes of it.

impl From<&reach_core::params::GraphParams> for GraphParams {
    fn from(p: &reach_core::params::GraphParams) -> GraphParams {
        let reach_core::params::GraphParams {
            n_nodes,
            k,
            k_max,
            k_step,
            w_x,
            w_q,
            w_c,
            max_joint_step,
            max_base_step,
            min_edge_steps,
            max_edge_states,
            ik_cost_threshold,
            ik_attempts,
            endpoint_ik_attempts,
            max_replans,
            build_sigma,
            query_sigma,
            sigma_shrink,
            enhance_rounds,
            enhance_samples,
            max_sample_factor,
            bridge_samples,
            seed,
            bounds_min: _, // on the wire in Workspace
            bounds_max: _,
        } = *p;
        GraphParams {
            n_nodes: u64_of(n_nodes),
            k: u64_of(k),
            k_max: u64_of(k_max),
            k_step: u64_of(k_step),
            w_x,
            w_q,
            w_c,
            max_joint_step,
            max_base_step,
            min_edge_steps: u64_of(min_edge_steps),
            ik_cost_threshold,
            max_replans: u64_of(max_replans),
            build_sigma,
            query_sigma,
            sigma_shrink,
            enhance_rounds: u64_of(enhance_rounds),
            enhance_samples: u64_of(enhance_samples),
            max_sample_factor: u64_of(max_sample_factor),
            seed,
            bridge_samples: u64_of(bridge_samples),
            max_edge_states: u64_of(max_edge_states),
            ik_attempts: u64_of(ik_attempts),
            endpoint_ik_attempts: u64_of(endpoint_ik_attempts),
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
        let reach_core::graph::Repairs {
            edges_checked,
            edges_removed,
            nodes_enhanced,
            replans,
        } = r;
        Repairs {
            edges_checked,
            edges_removed,
            nodes_enhanced,
            replans,
        }
    }
}

impl From<Repairs> for reach_core::graph::Repairs {
    fn from(r: Repairs) -> reach_core::graph::Repairs {
        let Repairs {
            edges_checked,
            edges_removed,
            nodes_enhanced,
            replans,
        } = r;
        reach_core::graph::Repairs {
            edges_checked,
            edges_removed,
            nodes_enhanced,
            replans,
        }
    }
}

impl From<reach_core::engine::PathResult> for QueryPathResponse {
    fn from(r: reach_core::engine::PathResult) -> QueryPathResponse {
        let reach_core::engine::PathResult {
            path,
            cost,
            from_library,
            positions,
            repairs,
        } = r;
        QueryPathResponse {
            path: path.into_iter().map(|q| Configuration { q }).collect(),
            cost,
            from_library,
            positions: positions.into_iter().map(Point3::from).collect(),
            repairs: Some(repairs.into()),
        }
    }
}

impl FromIterator<reach_core::engine::HeuristicAnswer> for QueryHeuristicResponse {
    fn from_iter<I: IntoIterator<Item = reach_core::engine::HeuristicAnswer>>(
        answers: I,
    ) -> QueryHeuristicResponse {
        let mut out = QueryHeuristicResponse::default();
        for a in answers {
            let reach_core::engine::HeuristicAnswer {
                cost,
                reason,
                from_library,
                reachable,
            } = a;
            out.costs.push(cost);
            out.reasons.push(reason);
            out.from_library.push(from_library);
            out.points_reachable.push(reachable);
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
        let reach_core::graph::Node {
            id,
            position,
            q,
            ik_cost,
            origin,
        } = n;
        Node {
            id,
            position: Some(position.into()),
            q,
            ik_cost,
            origin: NodeOrigin::from(origin).into(),
        }
    }
}

impl Graph {
    /// The wire form of a snapshot of the graph of the workspace `signature`.
    pub fn from_snapshot(snap: reach_core::graph::GraphSnapshot, signature: &str) -> Graph {
        let reach_core::graph::GraphSnapshot {
            next_id: _, // one past the largest id: the reader derives it
            nodes,
            edges,
            removed,
            built,
            build_seconds: _, // in GetStats
            counters: _,      // in GetStats
        } = snap;
        Graph {
            next_page_token: String::new(),
            nodes: nodes.into_iter().map(Node::from).collect(),
            edges: edges
                .into_iter()
                .map(|(from_id, to_id, e)| {
                    let reach_core::graph::Edge { cost, checked } = e;
                    Edge {
                        from_id,
                        to_id,
                        cost,
                        checked,
                    }
                })
                .collect(),
            removed_edges: removed
                .into_iter()
                .map(|r| {
                    let reach_core::graph::RemovedEdge {
                        from_id,
                        to_id,
                        reason,
                    } = r;
                    RemovedEdge {
                        from_id,
                        to_id,
                        reason,
                    }
                })
                .collect(),
            workspace_signature: signature.to_string(),
            built,
        }
    }
}

/// What is malformed in a [`Graph`] from the wire.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// A node without a position.
    #[error("graph node {node} has no position")]
    MissingPosition {
        /// The node's id.
        node: u32,
    },
    /// A node whose origin is not one of the known values.
    #[error("graph node {node} has origin {origin}")]
    UnknownOrigin {
        /// The node's id.
        node: u32,
        /// The value on the wire.
        origin: i32,
    },
    /// An edge naming a node the graph does not hold.
    #[error("graph edge {from} - {to} names a node the graph does not hold")]
    DanglingEdge {
        /// One end.
        from: u32,
        /// The other end.
        to: u32,
    },
    /// A QueryHeuristic answer whose list `list` does not hold one entry per pair asked.
    #[error("QueryHeuristic answer: {list} has {got} entries for {asked} pairs")]
    HeuristicLength {
        /// The list's field name.
        list: &'static str,
        /// Its length.
        got: usize,
        /// Pairs asked.
        asked: usize,
    },
    /// A QueryPath answer that is not a path: no configuration, a position per configuration
    /// missing, configurations of different lengths, or a cost that is not a finite number
    /// of at least 0.
    #[error("QueryPath answer: {0}")]
    BadPath(String),
}

impl QueryHeuristicResponse {
    /// The answers, one per pair asked, in order: each of the four lists must hold exactly
    /// `asked` entries (a server that sent fewer would otherwise leave pairs without a cost).
    ///
    /// # Errors
    /// [`WireError::HeuristicLength`] naming the first list of another length.
    pub fn answers(
        self,
        asked: usize,
    ) -> Result<Vec<reach_core::engine::HeuristicAnswer>, WireError> {
        let QueryHeuristicResponse {
            costs,
            reasons,
            from_library,
            points_reachable,
        } = self;
        for (list, got) in [
            ("costs", costs.len()),
            ("reasons", reasons.len()),
            ("from_library", from_library.len()),
            ("points_reachable", points_reachable.len()),
        ] {
            if got != asked {
                return Err(WireError::HeuristicLength { list, got, asked });
            }
        }
        Ok(costs
            .into_iter()
            .zip(reasons)
            .zip(from_library.into_iter().zip(points_reachable))
            .map(|((cost, reason), (from_library, reachable))| {
                reach_core::engine::HeuristicAnswer {
                    cost,
                    reason,
                    from_library,
                    reachable,
                }
            })
            .collect())
    }
}

/// A QueryPath answer from the wire, checked to be a path (repairs absent count as none).
impl TryFrom<QueryPathResponse> for reach_core::engine::PathResult {
    type Error = WireError;

    fn try_from(r: QueryPathResponse) -> Result<reach_core::engine::PathResult, WireError> {
        let QueryPathResponse {
            path,
            cost,
            from_library,
            positions,
            repairs,
        } = r;
        let bad = |m: String| Err(WireError::BadPath(m));
        let Some(first) = path.first() else {
            return bad("no configuration".to_string());
        };
        let dof = first.q.len();
        if let Some(i) = path.iter().position(|c| c.q.len() != dof) {
            return bad(format!(
                "configuration {i} has {} values, configuration 0 has {dof}",
                path[i].q.len()
            ));
        }
        if positions.len() != path.len() {
            return bad(format!(
                "{} positions for {} configurations",
                positions.len(),
                path.len()
            ));
        }
        if !(cost.is_finite() && cost >= 0.0) {
            return bad(format!("cost {cost} is not a finite number of at least 0"));
        }
        let repairs = repairs.map_or(reach_core::graph::Repairs::default(), Into::into);
        Ok(reach_core::engine::PathResult {
            path: path.into_iter().map(|c| c.q).collect(),
            positions: positions.iter().map(|p| [p.x, p.y, p.z]).collect(),
            cost,
            from_library,
            repairs,
        })
    }
}

/// The snapshot a [`Graph`] from the wire describes, for tools that draw or compare a served
/// graph (`next_id` is one past the largest node id; build time and counters are not on the
/// wire and come back zero). Removed edges may name removed nodes.
impl TryFrom<Graph> for reach_core::graph::GraphSnapshot {
    type Error = WireError;

    fn try_from(g: Graph) -> Result<reach_core::graph::GraphSnapshot, WireError> {
        use reach_core::graph;
        let Graph {
            nodes: wire_nodes,
            edges: wire_edges,
            removed_edges,
            workspace_signature: _, // checked by the caller against its own workspace
            built,
            next_page_token: _, // a page's place in a paged read, not part of the graph
        } = g;
        let mut nodes = Vec::with_capacity(wire_nodes.len());
        for n in wire_nodes {
            let Node {
                id,
                position,
                q,
                ik_cost,
                origin: wire_origin,
            } = n;
            let position = position.ok_or(WireError::MissingPosition { node: id })?;
            let origin = match NodeOrigin::try_from(wire_origin) {
                Ok(NodeOrigin::Sampled) => graph::NodeOrigin::Sampled,
                Ok(NodeOrigin::Enhanced) => graph::NodeOrigin::Enhanced,
                Ok(NodeOrigin::Endpoint) => graph::NodeOrigin::Endpoint,
                Ok(NodeOrigin::Unspecified) | Err(_) => {
                    return Err(WireError::UnknownOrigin {
                        node: id,
                        origin: wire_origin,
                    });
                }
            };
            nodes.push(graph::Node {
                id,
                position: [position.x, position.y, position.z],
                q,
                ik_cost,
                origin,
            });
        }
        let ids: std::collections::HashSet<u32> = nodes.iter().map(|n| n.id).collect();
        let mut edges = Vec::with_capacity(wire_edges.len());
        for e in wire_edges {
            let Edge {
                from_id,
                to_id,
                cost,
                checked,
            } = e;
            if !ids.contains(&from_id) || !ids.contains(&to_id) {
                return Err(WireError::DanglingEdge {
                    from: from_id,
                    to: to_id,
                });
            }
            edges.push((from_id, to_id, graph::Edge { cost, checked }));
        }
        let removed = removed_edges
            .into_iter()
            .map(|r| {
                let RemovedEdge {
                    from_id,
                    to_id,
                    reason,
                } = r;
                graph::RemovedEdge {
                    from_id,
                    to_id,
                    reason,
                }
            })
            .collect();
        Ok(graph::GraphSnapshot {
            next_id: nodes.iter().map(|n| n.id + 1).max().unwrap_or(0),
            nodes,
            edges,
            removed,
            built,
            build_seconds: 0.0,
            counters: graph::GraphCounters::default(),
        })
    }
}

impl From<reach_core::engine::LatencySummary> for LatencySummary {
    fn from(l: reach_core::engine::LatencySummary) -> LatencySummary {
        let reach_core::engine::LatencySummary {
            count,
            p50_us,
            p99_us,
            max_us,
        } = l;
        LatencySummary {
            count,
            p50_us,
            p99_us,
            max_us,
        }
    }
}

impl From<reach_core::engine::EngineStats> for Stats {
    fn from(s: reach_core::engine::EngineStats) -> Stats {
        let reach_core::engine::EngineStats {
            queries,
            library_hits,
            failures,
            graph,
            build_seconds,
            nodes,
            edges,
            library_latency,
            graph_latency,
            library_evicted,
        } = s;
        let reach_core::graph::GraphCounters {
            queries: graph_queries,
            edges_checked,
            edges_removed,
            nodes_enhanced,
            nodes_replaced,
            nodes_removed,
            nodes_evicted,
        } = graph;
        Stats {
            queries,
            library_hits,
            failures,
            edges_checked,
            edges_removed,
            nodes_enhanced,
            nodes_replaced,
            nodes_removed,
            graph_queries,
            build_time_s: build_seconds,
            node_count: u64_of(nodes),
            edge_count: u64_of(edges),
            library_latency: Some(library_latency.into()),
            graph_latency: Some(graph_latency.into()),
            nodes_evicted,
            library_paths_evicted: library_evicted,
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
        let back =
            reach_core::graph::GraphSnapshot::try_from(Graph::decode(bytes.as_slice()).unwrap())
                .unwrap();
        assert_eq!(back, snap);

        let parse = reach_core::graph::GraphSnapshot::try_from;
        let mut bad = Graph::from_snapshot(snap.clone(), "sig");
        bad.edges[0].to_id = 5;
        let e = parse(bad).unwrap_err();
        assert_eq!(e, WireError::DanglingEdge { from: 0, to: 5 });
        assert!(
            e.to_string()
                .contains("edge 0 - 5 names a node the graph does not hold")
        );
        let mut bad = Graph::from_snapshot(snap.clone(), "sig");
        bad.nodes[1].position = None;
        let id = bad.nodes[1].id;
        assert_eq!(parse(bad), Err(WireError::MissingPosition { node: id }));
        for origin in [NodeOrigin::Unspecified as i32, 99] {
            let mut bad = Graph::from_snapshot(snap.clone(), "sig");
            bad.nodes[0].origin = origin;
            let id = bad.nodes[0].id;
            assert_eq!(
                parse(bad),
                Err(WireError::UnknownOrigin { node: id, origin })
            );
        }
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

    fn heuristic_answer(n: usize) -> QueryHeuristicResponse {
        QueryHeuristicResponse {
            costs: (0..n).map(|i| i as f64).collect(),
            reasons: vec![String::new(); n],
            from_library: vec![true; n],
            points_reachable: vec![true; n],
        }
    }

    #[test]
    fn heuristic_answers_need_one_entry_per_pair_in_every_list() {
        let answers = heuristic_answer(3).answers(3).unwrap();
        assert_eq!(answers.len(), 3);
        assert_eq!(answers[2].cost, 2.0);
        assert!(answers[2].from_library && answers[2].reachable);
        assert_eq!(
            heuristic_answer(3).answers(4),
            Err(WireError::HeuristicLength {
                list: "costs",
                got: 3,
                asked: 4
            })
        );
        for list in ["reasons", "from_library", "points_reachable"] {
            let mut r = heuristic_answer(2);
            match list {
                "reasons" => r.reasons.pop().map(drop),
                "from_library" => r.from_library.pop().map(drop),
                _ => r.points_reachable.pop().map(drop),
            };
            let e = r.answers(2).unwrap_err();
            assert_eq!(
                e,
                WireError::HeuristicLength {
                    list,
                    got: 1,
                    asked: 2
                }
            );
            assert!(e.to_string().contains(list), "{e}");
        }
    }

    fn path_answer() -> QueryPathResponse {
        QueryPathResponse {
            path: vec![
                Configuration { q: vec![0.0; 3] },
                Configuration { q: vec![1.0; 3] },
            ],
            cost: 1.5,
            from_library: false,
            positions: vec![[0.0, 0.0, 1.0].into(), [1.0, 0.0, 1.0].into()],
            repairs: Some(Repairs {
                edges_checked: 4,
                edges_removed: 1,
                nodes_enhanced: 0,
                replans: 1,
            }),
        }
    }

    #[test]
    fn path_answers_are_checked_to_be_paths() {
        let r = reach_core::engine::PathResult::try_from(path_answer()).unwrap();
        assert_eq!(r.path, vec![vec![0.0; 3], vec![1.0; 3]]);
        assert_eq!(r.positions[1], [1.0, 0.0, 1.0]);
        assert_eq!(
            (r.cost, r.repairs.edges_checked, r.repairs.replans),
            (1.5, 4, 1)
        );
        let mut no_repairs = path_answer();
        no_repairs.repairs = None;
        let r = reach_core::engine::PathResult::try_from(no_repairs).unwrap();
        assert_eq!(r.repairs, reach_core::graph::Repairs::default());

        type Damage = fn(&mut QueryPathResponse);
        let broken: [(&str, Damage); 6] = [
            ("no configuration", |r| r.path.clear()),
            ("configuration 1 has 2 values", |r| {
                r.path[1].q.pop().map(drop).unwrap_or(())
            }),
            ("1 positions for 2 configurations", |r| {
                r.positions.truncate(1)
            }),
            ("cost NaN", |r| r.cost = f64::NAN),
            ("cost -1", |r| r.cost = -1.0),
            ("cost inf", |r| r.cost = f64::INFINITY),
        ];
        for (want, damage) in broken {
            let mut r = path_answer();
            damage(&mut r);
            let e = reach_core::engine::PathResult::try_from(r).unwrap_err();
            assert!(
                matches!(e, WireError::BadPath(_)) && e.to_string().contains(want),
                "{want}: {e}"
            );
        }
    }
}
