//! The policy graph: what the solver produces and what flies.
//!
//! Node 0 is always the *release* node: terminal, no action, it hands control to the
//! problem's default policy. Every other node carries an action and exactly one successor
//! per observation. The graph is entered at a start node — one for the whole initial belief,
//! or one per initial observation — and walked with a [`Cursor`]. The walking rules here are
//! the only ones: the solver's rollouts, `policy eval` and the flight executor all use
//! [`PolicyGraph::advance`], so what was optimised is what is evaluated and flown.

use super::Pomdp;

/// Index of a node in a [`PolicyGraph`].
pub type NodeId = u32;

/// The terminal node every graph starts with.
pub const RELEASE: NodeId = 0;

/// One node: an action and a successor for each observation.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Node {
    pub action: usize,
    pub next: Vec<NodeId>,
}

/// Where a walk starts.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Start {
    /// One start node for the initial belief.
    Node(NodeId),
    /// One entry node per initial observation (`None`: that observation never starts the
    /// graph). Also used to take control back from the default policy.
    ByObservation(Vec<Option<NodeId>>),
}

impl Start {
    /// The same start with every node id passed through `map`.
    pub fn map(&self, map: impl Fn(NodeId) -> NodeId) -> Start {
        match self {
            Start::Node(id) => Start::Node(map(*id)),
            Start::ByObservation(e) => {
                Start::ByObservation(e.iter().map(|o| o.map(&map)).collect())
            }
        }
    }

    /// The node a walk begins at, given the initial observation (if the problem has one);
    /// `None`: it begins released.
    pub fn entry(&self, initial_observation: Option<usize>) -> Option<NodeId> {
        match (self, initial_observation) {
            (Start::Node(id), _) => Some(*id),
            (Start::ByObservation(entries), Some(o)) => entries.get(o).copied().flatten(),
            (Start::ByObservation(_), None) => None,
        }
    }
}

/// A policy graph over `num_observations` observations. `nodes[0]` is the release node and
/// is stored as `None`.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyGraph {
    num_observations: usize,
    nodes: Vec<Option<Node>>,
    start: Start,
}

/// How many edges of one observation in a row a walk has just followed: what
/// [`Pomdp::max_run`] limits (the encounter model: steps without a detection).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Streak {
    /// The observation repeated (`usize::MAX` before any).
    pub observation: usize,
    pub length: usize,
}

impl Streak {
    /// No observation yet (a walk that starts at a node without one).
    pub const NONE: Streak = Streak {
        observation: usize::MAX,
        length: 0,
    };

    /// The streak after one more edge of `observation`.
    pub fn then(self, observation: usize) -> Streak {
        let length = if self.observation == observation {
            self.length + 1
        } else {
            1
        };
        Streak {
            observation,
            length,
        }
    }

    /// Whether `pomdp` hands control back at this streak (it is longer than allowed).
    pub fn releases<P: Pomdp>(self, pomdp: &P) -> bool {
        pomdp
            .max_run(self.observation)
            .is_some_and(|most| self.length > most)
    }
}

/// Who is in charge during a walk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Cursor {
    /// A non-terminal node of the graph, and the streak of observations that led to it.
    Node(NodeId, Streak),
    /// The problem's default policy (after release).
    Default,
}

impl Cursor {
    /// The cursor that stands on `id` after `streak`: the default policy if `id` is the
    /// release node.
    pub fn at(id: NodeId, streak: Streak) -> Cursor {
        if id == RELEASE {
            Cursor::Default
        } else {
            Cursor::Node(id, streak)
        }
    }

    /// Where a walk stands once `streak` has led it to `id`: on `id`, or released if the
    /// streak is longer than `pomdp` allows.
    pub fn following<P: Pomdp>(id: NodeId, streak: Streak, pomdp: &P) -> Cursor {
        if streak.releases(pomdp) {
            Cursor::Default
        } else {
            Cursor::at(id, streak)
        }
    }

    /// The node in charge, if any.
    pub fn node(self) -> Option<NodeId> {
        match self {
            Cursor::Node(id, _) => Some(id),
            Cursor::Default => None,
        }
    }
}

impl PolicyGraph {
    /// A graph holding only the release node, started at it.
    pub fn new(num_observations: usize, start: Start) -> Self {
        PolicyGraph {
            num_observations,
            nodes: vec![None],
            start,
        }
    }

    /// Builds a graph from parts, as read from a file; [`PolicyGraph::validate`] is the
    /// caller's job.
    pub fn from_parts(num_observations: usize, nodes: Vec<Option<Node>>, start: Start) -> Self {
        PolicyGraph {
            num_observations,
            nodes,
            start,
        }
    }

    pub fn num_observations(&self) -> usize {
        self.num_observations
    }
    pub fn len(&self) -> usize {
        self.nodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
    /// The node `id`, or `None` for the release node.
    pub fn node(&self, id: NodeId) -> Option<&Node> {
        self.nodes.get(id as usize).and_then(Option::as_ref)
    }
    pub fn nodes(&self) -> &[Option<Node>] {
        &self.nodes
    }
    pub fn start(&self) -> &Start {
        &self.start
    }
    pub fn set_start(&mut self, start: Start) {
        self.start = start;
    }

    /// Adds a node (or finds an identical one) and returns its id.
    pub fn insert(&mut self, node: Node) -> NodeId {
        debug_assert_eq!(node.next.len(), self.num_observations);
        if let Some(i) = self.nodes.iter().position(|n| n.as_ref() == Some(&node)) {
            return i as NodeId;
        }
        self.nodes.push(Some(node));
        (self.nodes.len() - 1) as NodeId
    }

    /// Points every edge and the start through `map` (old successor → new successor); the
    /// nodes keep their ids and actions. The graph may gain cycles.
    pub fn redirect(&mut self, map: impl Fn(NodeId) -> NodeId) {
        for node in self.nodes.iter_mut().flatten() {
            for next in &mut node.next {
                *next = map(*next);
            }
        }
        self.start = self.start.map(map);
    }

    /// Removes the most recently inserted node; only valid while nothing refers to it.
    pub fn pop_last(&mut self) {
        if self.nodes.len() > 1 {
            self.nodes.pop();
        }
    }

    /// Where a walk begins, given the initial observation (if the problem has one).
    pub fn enter(&self, initial_observation: Option<usize>) -> Cursor {
        let streak = initial_observation.map_or(Streak::NONE, |o| Streak::NONE.then(o));
        self.start
            .entry(initial_observation)
            .map_or(Cursor::Default, |id| Cursor::at(id, streak))
    }

    /// Where a walk at `cursor` stands: a released walk of a problem that restarts
    /// ([`Pomdp::restarts`]) is back at the single start node (unless that is the release
    /// node); anything else stays where it is.
    pub fn resolve<P: Pomdp>(&self, pomdp: &P, cursor: Cursor) -> Cursor {
        match (cursor, &self.start) {
            (Cursor::Default, &Start::Node(id)) if pomdp.restarts() => Cursor::at(id, Streak::NONE),
            (c, _) => c,
        }
    }

    /// The action to take at `cursor` in `state`.
    pub fn action<P: Pomdp>(&self, pomdp: &P, cursor: Cursor, state: &P::State) -> usize {
        match cursor.node().and_then(|id| self.node(id)) {
            Some(n) => n.action,
            None => pomdp.default_action(state),
        }
    }

    /// The cursor after `observation`: follow the node's edge, unless the streak of this
    /// observation has grown longer than the problem allows ([`Pomdp::max_run`]: then
    /// release), and re-enter from the default policy where an entry node exists.
    pub fn advance<P: Pomdp>(&self, pomdp: &P, cursor: Cursor, observation: usize) -> Cursor {
        match cursor {
            Cursor::Node(id, streak) => match self.node(id) {
                Some(n) => self.resolve(
                    pomdp,
                    Cursor::following(n.next[observation], streak.then(observation), pomdp),
                ),
                None => Cursor::Default,
            },
            Cursor::Default => match &self.start {
                Start::ByObservation(entries) => entries
                    .get(observation)
                    .copied()
                    .flatten()
                    .map_or(Cursor::Default, |id| {
                        Cursor::following(id, Streak::NONE.then(observation), pomdp)
                    }),
                Start::Node(_) => Cursor::Default,
            },
        }
    }

    /// Start nodes, in order.
    fn start_ids(&self) -> Vec<NodeId> {
        match &self.start {
            Start::Node(id) => vec![*id],
            Start::ByObservation(e) => e.iter().flatten().copied().collect(),
        }
    }

    /// The graph restricted to nodes reachable from the start, renumbered in
    /// breadth-first order from the start (release node stays 0).
    pub fn pruned(&self) -> PolicyGraph {
        let mut order: Vec<NodeId> = vec![RELEASE];
        let mut new_id = vec![None; self.nodes.len()];
        new_id[0] = Some(RELEASE);
        let mut queue: std::collections::VecDeque<NodeId> = self.start_ids().into();
        while let Some(id) = queue.pop_front() {
            if new_id[id as usize].is_some() {
                continue;
            }
            new_id[id as usize] = Some(order.len() as NodeId);
            order.push(id);
            if let Some(n) = self.node(id) {
                queue.extend(n.next.iter().copied());
            }
        }
        self.renumbered(&order, |id| {
            new_id[id as usize].expect("reachable node was numbered")
        })
    }

    /// The graph of the nodes in `order` (old ids; the new id of `order[i]` is i, which
    /// `map` gives for each old id), edges and start renumbered alike.
    pub fn renumbered(&self, order: &[NodeId], map: impl Fn(NodeId) -> NodeId) -> PolicyGraph {
        let nodes = order
            .iter()
            .map(|&id| {
                self.node(id).map(|n| Node {
                    action: n.action,
                    next: n.next.iter().map(|&s| map(s)).collect(),
                })
            })
            .collect();
        let start = self.start.map(map);
        PolicyGraph {
            num_observations: self.num_observations,
            nodes,
            start,
        }
    }

    /// The graph renumbered so that every node's successors are older than it (children
    /// first), as acyclic solver graphs are; `None` if it has a cycle (a hand-written graph,
    /// or a finite-state problem's solved one, may).
    pub fn oldest_first(&self) -> Option<PolicyGraph> {
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            New,
            Open,
            Done(NodeId),
        }
        fn visit(
            graph: &PolicyGraph,
            id: NodeId,
            marks: &mut [Mark],
            order: &mut Vec<NodeId>,
        ) -> bool {
            match marks[id as usize] {
                Mark::Done(_) => return true,
                Mark::Open => return false,
                Mark::New => {}
            }
            marks[id as usize] = Mark::Open;
            let next = graph.node(id).map_or(&[][..], |n| &n.next[..]);
            if !next.iter().all(|&n| visit(graph, n, marks, order)) {
                return false;
            }
            marks[id as usize] = Mark::Done(order.len() as NodeId);
            order.push(id);
            true
        }
        let graph = self;
        let mut marks = vec![Mark::New; graph.len()];
        let mut order = Vec::with_capacity(graph.len());
        for id in 0..graph.len() as NodeId {
            if !visit(graph, id, &mut marks, &mut order) {
                return None;
            }
        }
        Some(graph.renumbered(&order, |id| match marks[id as usize] {
            Mark::Done(new) => new,
            _ => unreachable!("every node was numbered"),
        }))
    }

    /// Checks that every edge and start points at a node, every node has an action below
    /// `num_actions` and a successor for every observation, and node 0 is the release node.
    pub fn validate(&self, num_actions: usize) -> Result<(), String> {
        let n = self.nodes.len();
        if n == 0 || self.nodes[0].is_some() {
            return Err("node 0 must be the terminal release node".into());
        }
        for (i, node) in self.nodes.iter().enumerate().skip(1) {
            let Some(node) = node else {
                return Err(format!("node {i} is terminal, but only node 0 may be"));
            };
            if node.action >= num_actions {
                return Err(format!(
                    "node {i} has action {} but the model has {num_actions} actions",
                    node.action
                ));
            }
            if node.next.len() != self.num_observations {
                return Err(format!(
                    "node {i} has {} successors but the model has {} observations (one successor each)",
                    node.next.len(),
                    self.num_observations
                ));
            }
            if let Some((o, s)) = node.next.iter().enumerate().find(|(_, &s)| s as usize >= n) {
                return Err(format!("node {i}, observation {o}: edge to node {s}, which does not exist (nodes 0..{})", n - 1));
            }
        }
        match &self.start {
            Start::Node(id) if *id as usize >= n => Err(format!(
                "start node {id} does not exist (nodes 0..{})",
                n - 1
            )),
            Start::ByObservation(e) if e.len() != self.num_observations => Err(format!(
                "start has {} entries but the model has {} observations",
                e.len(),
                self.num_observations
            )),
            Start::ByObservation(e) => match e
                .iter()
                .enumerate()
                .find(|(_, s)| s.is_some_and(|s| s as usize >= n))
            {
                Some((o, s)) => Err(format!(
                    "start entry for observation {o} is node {}, which does not exist",
                    s.unwrap_or(0)
                )),
                None => Ok(()),
            },
            Start::Node(_) => Ok(()),
        }
    }

    /// Graphviz rendering, with action and observation names from the problem.
    pub fn to_dot(
        &self,
        action_name: impl Fn(usize) -> String,
        observation_name: impl Fn(usize) -> String,
    ) -> String {
        let mut out = String::from(
            "digraph policy {\n  rankdir=LR;\n  node [shape=box, fontname=\"Helvetica\"];\n",
        );
        out.push_str("  n0 [label=\"0: release\\n(default policy)\", shape=doubleoctagon];\n");
        for (i, node) in self.nodes.iter().enumerate().skip(1) {
            if let Some(node) = node {
                out.push_str(&format!(
                    "  n{i} [label=\"{i}: {}\"];\n",
                    action_name(node.action)
                ));
            }
        }
        match &self.start {
            Start::Node(id) => {
                out.push_str(&format!("  start [shape=point];\n  start -> n{id};\n"))
            }
            Start::ByObservation(e) => {
                out.push_str("  start [shape=point];\n");
                for (o, id) in e.iter().enumerate() {
                    if let Some(id) = id {
                        out.push_str(&format!(
                            "  start -> n{id} [label=\"{}\", style=dashed];\n",
                            observation_name(o)
                        ));
                    }
                }
            }
        }
        for (i, node) in self.nodes.iter().enumerate() {
            if let Some(node) = node {
                for (o, s) in node.next.iter().enumerate() {
                    out.push_str(&format!(
                        "  n{i} -> n{s} [label=\"{}\"];\n",
                        observation_name(o)
                    ));
                }
            }
        }
        out.push_str("}\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> PolicyGraph {
        // 1 -(0)-> 2 -(any)-> release; node 3 unreachable.
        let mut g = PolicyGraph::new(2, Start::Node(0));
        let a = g.insert(Node {
            action: 1,
            next: vec![RELEASE, RELEASE],
        });
        let b = g.insert(Node {
            action: 0,
            next: vec![a, RELEASE],
        });
        g.insert(Node {
            action: 1,
            next: vec![b, b],
        });
        g.set_start(Start::Node(b));
        g
    }

    #[test]
    fn identical_nodes_are_reused() {
        let mut g = chain();
        let before = g.len();
        assert_eq!(
            g.insert(Node {
                action: 1,
                next: vec![RELEASE, RELEASE]
            }),
            1
        );
        assert_eq!(g.len(), before);
    }

    #[test]
    fn pruning_keeps_only_reachable_nodes_in_breadth_first_order() {
        let g = chain().pruned();
        assert_eq!(g.len(), 3);
        assert_eq!(g.start(), &Start::Node(1));
        assert_eq!(g.node(1).unwrap().next, vec![2, RELEASE]);
        assert!(g.validate(2).is_ok());
    }

    #[test]
    fn redirecting_a_node_points_every_edge_at_its_replacement_and_may_close_a_cycle() {
        let mut g = chain();
        // Node 1 replaced by node 3, whose edges lead back to node 2: 2 → 3 → 2.
        g.redirect(|id| if id == 1 { 3 } else { id });
        assert_eq!(g.node(2).unwrap().next, vec![3, RELEASE]);
        assert_eq!(g.node(3).unwrap().next, vec![2, 2]);
        assert_eq!(g.start(), &Start::Node(2));
        let reachable = g.pruned();
        assert_eq!(reachable.len(), 3, "node 1 is no longer reachable");
        assert!(reachable.validate(2).is_ok());
        g.redirect(|id| if id == 2 { 3 } else { id });
        assert_eq!(g.start(), &Start::Node(3), "the start is redirected too");
    }

    /// A problem with two observations where observation 0 may repeat at most twice; with
    /// `restarts`, a released walk starts over at the start node.
    struct Limited {
        restarts: bool,
    }
    const LIMITED: Limited = Limited { restarts: false };
    impl Pomdp for Limited {
        type State = ();
        fn num_actions(&self) -> usize {
            2
        }
        fn num_observations(&self) -> usize {
            2
        }
        fn action_name(&self, a: usize) -> String {
            a.to_string()
        }
        fn observation_name(&self, o: usize) -> String {
            o.to_string()
        }
        fn discount(&self) -> f64 {
            0.9
        }
        fn max_abs_reward(&self) -> f64 {
            1.0
        }
        fn sample_initial_state(&self, _: &mut crate::rng::Rng) {}
        fn step(&self, _: &(), _: usize, _: &mut crate::rng::Rng) -> crate::pomdp::Step<()> {
            crate::pomdp::Step {
                state: (),
                observation: 0,
                reward: 0.0,
            }
        }
        fn is_terminal(&self, _: &()) -> bool {
            false
        }
        fn upper_bound(&self, _: &()) -> f64 {
            0.0
        }
        fn default_action(&self, _: &()) -> usize {
            1
        }
        fn max_run(&self, observation: usize) -> Option<usize> {
            (observation == 0).then_some(2)
        }
        fn restarts(&self) -> bool {
            self.restarts
        }
    }

    #[test]
    fn a_streak_longer_than_max_run_releases_and_another_observation_resets_it() {
        // One node that loops on every observation.
        let g = PolicyGraph::from_parts(
            2,
            vec![
                None,
                Some(Node {
                    action: 0,
                    next: vec![1, 1],
                }),
            ],
            Start::Node(1),
        );
        let walk = |observations: &[usize]| {
            observations
                .iter()
                .fold(g.enter(None), |c, &o| g.advance(&LIMITED, c, o))
        };
        assert_eq!(walk(&[0, 0]).node(), Some(1), "two in a row are allowed");
        assert_eq!(walk(&[0, 0, 0]), Cursor::Default, "the third releases");
        assert_eq!(
            walk(&[0, 0, 1, 0, 0]).node(),
            Some(1),
            "1 resets the streak"
        );
        assert_eq!(walk(&[1, 1, 1, 1]).node(), Some(1), "1 is not limited");
        assert_eq!(
            g.action(&LIMITED, walk(&[0, 0, 0]), &()),
            1,
            "default policy"
        );
        assert_eq!(
            Streak::NONE.then(0).then(0).then(1),
            Streak {
                observation: 1,
                length: 1
            }
        );
    }

    #[test]
    fn a_problem_that_restarts_continues_a_released_walk_at_the_start() {
        let g = chain();
        let restarting = Limited { restarts: true };
        let walk = |p: &Limited, observations: &[usize]| {
            observations
                .iter()
                .fold(g.enter(None), |c, &o| g.advance(p, c, o))
        };
        // Start 2 -(1)-> release.
        assert_eq!(walk(&LIMITED, &[1]), Cursor::Default);
        assert_eq!(walk(&restarting, &[1]).node(), Some(2), "back at the start");
        // 2 -(0)-> 1 -(0)-> release: the streak of 0s is over once the walk restarts.
        assert_eq!(walk(&restarting, &[0, 0]), Cursor::Node(2, Streak::NONE));
        assert_eq!(walk(&restarting, &[0, 0, 0]).node(), Some(1));
        // A graph started at the release node has nothing to restart at.
        let empty = PolicyGraph::new(2, Start::Node(RELEASE));
        assert_eq!(empty.resolve(&restarting, Cursor::Default), Cursor::Default);
    }

    #[test]
    fn validation_names_the_dangling_edge() {
        let g = PolicyGraph::from_parts(
            2,
            vec![
                None,
                Some(Node {
                    action: 0,
                    next: vec![0, 5],
                }),
            ],
            Start::Node(1),
        );
        let err = g.validate(2).unwrap_err();
        assert!(
            err.contains("node 1, observation 1: edge to node 5"),
            "{err}"
        );
        let g = PolicyGraph::from_parts(
            2,
            vec![
                None,
                Some(Node {
                    action: 0,
                    next: vec![0],
                }),
            ],
            Start::Node(1),
        );
        assert!(g.validate(2).unwrap_err().contains("one successor each"));
        let g = PolicyGraph::from_parts(
            2,
            vec![
                None,
                Some(Node {
                    action: 4,
                    next: vec![0, 0],
                }),
            ],
            Start::Node(1),
        );
        assert!(g.validate(2).unwrap_err().contains("action 4"));
    }
}
