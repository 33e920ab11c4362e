//! The node graph: resolved recipe nodes checked against the op registry, deduplicated by
//! their structural id, in topological order.
//!
//! A node's *id* is blake3 over its op, op version, code fingerprint, key parameters and the
//! ids (and output names) of its inputs: two rows of a table that compute the same thing get
//! the same id and become one node. Its *key* (see [`super::key`]) replaces input ids by input
//! content digests and is only known once the inputs are built.

pub use super::node::GraphNode;
use super::op::{Op, PrepareContext, Prepared, Producer, Signature};
use super::registry::Registry;
use crate::recipe::recipe_file::{NodeSpec, RecipeSpec};
use crate::recipe::sources::Sources;
use crate::recipe::suggestion::did_you_mean;
use crate::recipe::value::{Item, Value};
use crate::recipe::{Diagnostic, Span};
use crate::store::Digest;
use std::collections::BTreeMap;
use std::path::Path;

/// Nodes in topological order: every input precedes its consumer.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    pub nodes: Vec<GraphNode>,
    by_id: BTreeMap<Digest, usize>,
}

impl Graph {
    /// The index of a node by id.
    pub fn find(&self, id: &Digest) -> Option<usize> {
        self.by_id.get(id).copied()
    }

    /// The indices of nodes nothing else consumes.
    pub fn sinks(&self) -> Vec<usize> {
        let mut consumed = vec![false; self.nodes.len()];
        for node in &self.nodes {
            for (producer, _) in node.inputs.values() {
                consumed[*producer] = true;
            }
        }
        (0..self.nodes.len()).filter(|&i| !consumed[i]).collect()
    }

    /// `index` and everything it depends on, in topological order.
    pub fn ancestors(&self, index: usize) -> Vec<usize> {
        let mut keep = vec![false; self.nodes.len()];
        keep[index] = true;
        for i in (0..=index).rev() {
            if keep[i] {
                for (producer, _) in self.nodes[i].inputs.values() {
                    keep[*producer] = true;
                }
            }
        }
        (0..self.nodes.len()).filter(|&i| keep[i]).collect()
    }

    /// Adds a node or, when an identical one exists, adds `label` to it. Returns its index.
    pub fn insert(&mut self, mut node: GraphNode) -> usize {
        node.id = structural_id(&node, &self.nodes);
        if let Some(&existing) = self.by_id.get(&node.id) {
            for label in node.labels {
                if !self.nodes[existing].labels.contains(&label) {
                    self.nodes[existing].labels.push(label);
                }
            }
            return existing;
        }
        self.nodes.push(node);
        let index = self.nodes.len() - 1;
        self.by_id.insert(self.nodes[index].id, index);
        index
    }
}

fn structural_id(node: &GraphNode, nodes: &[GraphNode]) -> Digest {
    super::key::identity_digest(
        node,
        node.inputs.iter().map(|(name, (producer, output))| {
            (
                name.as_str(),
                (nodes[*producer].id.to_string(), output.as_str()),
            )
        }),
    )
}

/// Adds a resolved recipe's nodes to a graph.
pub struct GraphBuilder<'a> {
    pub registry: &'a Registry,
    pub sources: &'a Sources,
    pub graph: Graph,
}

impl<'a> GraphBuilder<'a> {
    pub fn new(registry: &'a Registry, sources: &'a Sources) -> Self {
        Self {
            registry,
            sources,
            graph: Graph::default(),
        }
    }

    /// Adds every node of `recipe`, labelled `context › node`; returns node name → index.
    pub fn add_recipe(
        &mut self,
        recipe: &RecipeSpec,
        context: &str,
    ) -> Result<BTreeMap<String, usize>, Diagnostic> {
        let order = self.topological_order(recipe)?;
        let mut indices: BTreeMap<String, usize> = BTreeMap::new();
        for name in order {
            let spec = &recipe.nodes[&name];
            let op = self.op_of(spec)?;
            let (mut prepared, context_dirs) = self.prepare(op, spec)?;
            prepared.resources = prepared.resources.with_request(&spec.resources);
            self.check_input_names(spec, &prepared.signature)?;
            let inputs = self.connect_inputs(spec, &indices)?;
            op.check_inputs(&prepared.run_params, &self.producers(&inputs))
                .map_err(|e| self.node_params_error(spec, e))?;
            let input_sources = self.input_sources(&inputs);
            let mut node = GraphNode::new(op, prepared, inputs, format!("{context} › {name}"));
            node.input_sources = input_sources;
            node.field_dirs = context_dirs.field_dirs;
            let index = self.graph.insert(node);
            indices.insert(name, index);
        }
        Ok(indices)
    }

    /// The registered op a node names.
    fn op_of(&self, spec: &NodeSpec) -> Result<&'a dyn Op, Diagnostic> {
        self.registry.get(&spec.op).ok_or_else(|| {
            Diagnostic::at(
                self.sources,
                spec.op_span,
                format!("unknown op `{}`", spec.op),
            )
            .with_optional_hint(
                did_you_mean(&spec.op, self.registry.names())
                    .or_else(|| Some("`gra-repro ops` lists the ops".to_string())),
            )
        })
    }

    /// The op's `prepare` of the node's fields, each field's relative paths read against the
    /// folder of the file that wrote it.
    fn prepare(
        &self,
        op: &dyn Op,
        spec: &NodeSpec,
    ) -> Result<(Prepared, PrepareContext), Diagnostic> {
        let params = spec
            .fields
            .to_json()
            .map(serde_json::Value::Object)
            .map_err(|e| Diagnostic::at(self.sources, e.span, e.message))?;
        let mut context_dirs = PrepareContext::default();
        for (field, entry) in &spec.fields.entries {
            let file = self.sources.file(entry.item.span.file);
            let dir = file
                .path
                .as_deref()
                .and_then(Path::parent)
                .map(Path::to_path_buf)
                .unwrap_or_else(|| std::env::current_dir().unwrap_or_default());
            context_dirs.field_dirs.insert(field.clone(), dir);
        }
        let prepared = op
            .prepare(&params, &context_dirs)
            .map_err(|e| self.node_params_error(spec, e))?;
        Ok((prepared, context_dirs))
    }

    /// Every input the node names is one the op takes, and every input it requires is named.
    fn check_input_names(&self, spec: &NodeSpec, signature: &Signature) -> Result<(), Diagnostic> {
        for (input, reference) in &spec.inputs {
            if !signature.accepts(input) {
                let known: Vec<&str> = signature
                    .required
                    .iter()
                    .chain(&signature.optional)
                    .map(String::as_str)
                    .collect();
                return Err(Diagnostic::at(
                    self.sources,
                    reference.span,
                    format!("op `{}` has no input `{input}`", spec.op),
                )
                .with_optional_hint(
                    did_you_mean(input, known.iter().copied())
                        .or_else(|| Some(format!("its inputs: {}", known.join(", ")))),
                ));
            }
        }
        for required in &signature.required {
            if !spec.inputs.contains_key(required) {
                return Err(Diagnostic::at(
                    self.sources,
                    spec.name_span,
                    format!("node `{}` needs the input `{required}`", spec.name),
                )
                .with_hint(format!(
                    "add `in = {{ {required} = \"NODE.OUTPUT\" }}` to the node"
                )));
            }
        }
        Ok(())
    }

    /// Input name → (producing node, its output), each output checked to be one its producer
    /// has; `indices` holds the recipe's nodes added so far.
    fn connect_inputs(
        &self,
        spec: &NodeSpec,
        indices: &BTreeMap<String, usize>,
    ) -> Result<BTreeMap<String, (usize, String)>, Diagnostic> {
        let mut inputs = BTreeMap::new();
        for (input, reference) in &spec.inputs {
            let producer = indices[&reference.node];
            let outputs = &self.graph.nodes[producer].outputs;
            if !outputs.contains(&reference.output) {
                return Err(Diagnostic::at(
                    self.sources,
                    reference.span,
                    format!(
                        "node `{}` has no output `{}`",
                        reference.node, reference.output
                    ),
                )
                .with_optional_hint(
                    did_you_mean(&reference.output, outputs.iter().map(String::as_str))
                        .or_else(|| Some(format!("its outputs: {}", outputs.join(", ")))),
                ));
            }
            inputs.insert(input.clone(), (producer, reference.output.clone()));
        }
        Ok(inputs)
    }

    /// The files or folders `source` nodes read for the inputs they feed.
    fn input_sources(
        &self,
        inputs: &BTreeMap<String, (usize, String)>,
    ) -> BTreeMap<String, std::path::PathBuf> {
        inputs
            .iter()
            .filter_map(|(input, (producer, _))| {
                let node = &self.graph.nodes[*producer];
                let path = node.local["path"]
                    .as_str()
                    .filter(|_| node.op == "source")?;
                Some((
                    input.clone(),
                    super::paths::lexically_normal(std::path::Path::new(path)),
                ))
            })
            .collect()
    }

    /// What the op's `check_inputs` may know of each input's producer.
    fn producers(
        &self,
        inputs: &BTreeMap<String, (usize, String)>,
    ) -> BTreeMap<String, Producer<'_>> {
        inputs
            .iter()
            .map(|(input, (producer, output))| {
                let node = &self.graph.nodes[*producer];
                let producer = Producer {
                    op: node.op,
                    label: node.label(),
                    items: node.output_items.get(output.as_str()).copied(),
                    local: &node.local,
                };
                (input.clone(), producer)
            })
            .collect()
    }

    /// A parameter error of the node placed in its fields.
    fn node_params_error(&self, spec: &NodeSpec, error: super::op::ParamsError) -> Diagnostic {
        let fields_item = Item {
            value: Value::Table(spec.fields.clone()),
            span: spec.name_span,
        };
        self.params_error(spec.name.as_str(), spec.name_span, &fields_item, error)
    }

    fn params_error(
        &self,
        node: &str,
        node_span: Span,
        fields: &Item,
        error: super::op::ParamsError,
    ) -> Diagnostic {
        if let Some((field, expected)) =
            crate::recipe::table_file::parse_unknown_field(&error.message)
        {
            let span = match &fields.value {
                Value::Table(t) => t.get(&field).map(|e| e.key_span).unwrap_or(node_span),
                _ => node_span,
            };
            let expected: Vec<&str> = expected
                .iter()
                .map(String::as_str)
                .filter(|e| *e != "op" && *e != "in")
                .collect();
            return Diagnostic::at(
                self.sources,
                span,
                format!("unknown field `{field}` in node `{node}`"),
            )
            .with_optional_hint(
                did_you_mean(&field, expected.iter().copied())
                    .or_else(|| Some(format!("the fields of this op: {}", expected.join(", ")))),
            );
        }
        let span = if error.path.is_empty() {
            node_span
        } else {
            fields.span_at(&error.path)
        };
        let place = if error.path.is_empty() {
            String::new()
        } else {
            format!(
                " (`{}`)",
                crate::recipe::table_file::display_steps(&error.path)
            )
        };
        let message = error
            .message
            .split(" at line ")
            .next()
            .unwrap_or(&error.message)
            .to_string();
        Diagnostic::at(
            self.sources,
            span,
            format!("node `{node}`{place}: {message}"),
        )
        .with_optional_hint(error.hint)
    }

    /// Node names in dependency order (ties by name); a cycle is an error at the input that
    /// closes it.
    fn topological_order(&self, recipe: &RecipeSpec) -> Result<Vec<String>, Diagnostic> {
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            None,
            Active,
            Done,
        }
        let names: Vec<&String> = recipe.nodes.keys().collect();
        let mut marks: BTreeMap<&str, Mark> =
            names.iter().map(|n| (n.as_str(), Mark::None)).collect();
        let mut order = Vec::new();
        fn visit<'r>(
            name: &'r str,
            recipe: &'r RecipeSpec,
            marks: &mut BTreeMap<&'r str, Mark>,
            order: &mut Vec<String>,
            path: &mut Vec<&'r str>,
            sources: &Sources,
        ) -> Result<(), Diagnostic> {
            match marks[name] {
                Mark::Done => return Ok(()),
                Mark::Active => unreachable!("checked before recursing"),
                Mark::None => {}
            }
            marks.insert(name, Mark::Active);
            path.push(name);
            for input in recipe.nodes[name].inputs.values() {
                if marks[input.node.as_str()] == Mark::Active {
                    let start = path.iter().position(|n| *n == input.node).unwrap_or(0);
                    let mut cycle: Vec<&str> = path[start..].to_vec();
                    cycle.push(&input.node);
                    return Err(Diagnostic::at(
                        sources,
                        input.span,
                        format!("the nodes form a cycle: {}", cycle.join(" → ")),
                    )
                    .with_hint(
                        "a node cannot depend on its own output; remove one of these inputs",
                    ));
                }
                visit(&input.node, recipe, marks, order, path, sources)?;
            }
            path.pop();
            marks.insert(name, Mark::Done);
            order.push(name.to_string());
            Ok(())
        }
        for name in names {
            visit(
                name,
                recipe,
                &mut marks,
                &mut order,
                &mut Vec::new(),
                self.sources,
            )?;
        }
        Ok(order)
    }
}
