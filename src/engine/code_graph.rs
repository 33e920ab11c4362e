//! The import graph of the crate's source files, from which every op's code fingerprint is
//! computed. This file is compiled into `build.rs`, which writes the fingerprint table, and, for
//! its tests, into the crate; it uses nothing of the crate.
//!
//! Each file is parsed (`syn`) and reduced to its tokens without comments, doc comments and
//! test-only code (`#[cfg(test)]` items, `#[test]` functions, and the files of `#[cfg(test)]`
//! module declarations). Its edges go to every crate file it names: `use` trees (grouped,
//! renamed, `self`, globs) and every path in its code and macro arguments, resolved through
//! `crate::`, `self::`, `super::`, child modules and the file's own `use` names, each to the
//! file of the longest module prefix it names. A file also reaches every file that holds an
//! `impl` of one of its types, since a method called on the type may live there. An op's
//! fingerprint is blake3 over the reduced text of every file reachable from its own file. The
//! graph errs towards more edges (a re-exporting `mod.rs` reaches all it re-exports): an extra
//! edge costs a rebuild, a missing one a stale cache hit.
//!
//! An op's key follows what computes its outputs, not the machinery around it: the files of
//! [`INFRASTRUCTURE`] (the scheduler, the store, the recipe parser, the command line) are
//! neither hashed into a fingerprint nor followed, so an edit to them moves no key. The few
//! parts of that machinery that do decide what a key or an output's bytes are (canonical JSON,
//! the key's layout, digests, tree manifests, the record format: [`KEY_SEMANTICS`]) are
//! versioned instead, by one explicit constant (`engine::fingerprint::KEY_SEMANTICS_VERSION`)
//! that enters every key; a test fails when their code changes and that constant does not.

use std::collections::{BTreeMap, BTreeSet};

/// The crate's infrastructure, by path prefix: in no op's fingerprint, and not followed.
pub const INFRASTRUCTURE: &[&str] = &[
    "src/cli/",
    "src/engine/",
    "src/main.rs",
    "src/recipe/",
    "src/store/",
];

/// The infrastructure files whose code decides what a key or an output's bytes are; their
/// reduced text is pinned, with the version that enters every key, by
/// `engine::fingerprint::KEY_SEMANTICS`.
pub const KEY_SEMANTICS: &[&str] = &[
    "src/engine/canonical.rs",
    "src/engine/key.rs",
    "src/store/canonical_json.rs",
    "src/store/digest.rs",
    "src/store/node_record.rs",
    "src/store/tree.rs",
];

use proc_macro2::{TokenStream, TokenTree};
use quote::ToTokens;
use syn::visit::Visit;
use syn::visit_mut::VisitMut;

/// A crate's source files (keyed by their path from the crate root, `src/…`, with `/`) and
/// the edges between them.
#[derive(Clone, Debug)]
pub struct CodeGraph {
    files: BTreeMap<String, Parsed>,
    /// Module path → the file that holds it (inline modules map to their file).
    modules: BTreeMap<Vec<String>, String>,
    /// The files of test-only modules: in no fingerprint.
    test_only: BTreeSet<String>,
    edges: BTreeMap<String, BTreeSet<String>>,
    /// The bytes of included data files (`include_str!`), set by the caller.
    data: BTreeMap<String, Vec<u8>>,
    /// Path prefixes no fingerprint enters ([`INFRASTRUCTURE`] for the crate's own).
    boundary: Vec<String>,
}

#[derive(Clone, Debug)]
struct Parsed {
    module: Vec<String>,
    normalized: String,
    /// Paths named in the file, with the module they appear in.
    refs: Vec<(Vec<String>, Vec<String>)>,
    /// Self types of the file's `impl` blocks, with their module.
    impls: Vec<(Vec<String>, Vec<String>)>,
    /// `use` names: (module, name) → the path they stand for.
    aliases: BTreeMap<(Vec<String>, String), Vec<String>>,
    inline_modules: Vec<Vec<String>>,
    /// Child modules declared `#[cfg(test)] mod name;`.
    test_children: Vec<Vec<String>>,
    /// Files read by `include_str!` / `include_bytes!`, from the crate root.
    includes: Vec<String>,
}

impl CodeGraph {
    /// Parses every file and resolves the edges. `sources` maps `src/…` paths to their text;
    /// `src/main.rs` and any other binary root are ordinary files no library file reaches.
    pub fn new(sources: &BTreeMap<String, String>) -> Result<Self, String> {
        let mut files = BTreeMap::new();
        for (path, text) in sources {
            let module = module_of(path).ok_or_else(|| format!("{path}: not under src/"))?;
            files.insert(path.clone(), parse(path, module, text)?);
        }
        Ok(Self::link(files))
    }

    /// The graph with one file's text replaced (parsing only that file).
    pub fn with_source(&self, path: &str, text: &str) -> Result<Self, String> {
        let module = module_of(path).ok_or_else(|| format!("{path}: not under src/"))?;
        let mut files = self.files.clone();
        files.insert(path.to_string(), parse(path, module, text)?);
        let mut graph = Self::link(files);
        graph.data = self.data.clone();
        graph.boundary = self.boundary.clone();
        Ok(graph)
    }

    /// The graph with fingerprints stopping at files under these path prefixes: such a file
    /// is neither hashed nor followed (unless it is the root itself).
    pub fn with_boundary(mut self, prefixes: &[&str]) -> Self {
        self.boundary = prefixes.iter().map(|p| p.to_string()).collect();
        self
    }

    fn outside(&self, file: &str) -> bool {
        self.boundary
            .iter()
            .any(|prefix| file.starts_with(prefix.as_str()))
    }

    fn link(files: BTreeMap<String, Parsed>) -> Self {
        let mut modules = BTreeMap::new();
        for (path, parsed) in &files {
            modules.insert(parsed.module.clone(), path.clone());
        }
        for (path, parsed) in &files {
            for inline in &parsed.inline_modules {
                modules
                    .entry(inline.clone())
                    .or_insert_with(|| path.clone());
            }
        }
        let mut test_only = BTreeSet::new();
        for parsed in files.values() {
            for child in &parsed.test_children {
                for (module, path) in &modules {
                    if module.starts_with(child) {
                        test_only.insert(path.clone());
                    }
                }
            }
        }
        let mut graph = Self {
            files,
            modules,
            test_only,
            edges: BTreeMap::new(),
            data: BTreeMap::new(),
            boundary: Vec::new(),
        };
        let mut edges: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (path, parsed) in &graph.files {
            let own = edges.entry(path.clone()).or_default();
            for (module, named) in &parsed.refs {
                if let Some(target) = graph.file_of(parsed, module, named) {
                    own.insert(target);
                }
            }
        }
        for (path, parsed) in &graph.files {
            for (module, self_type) in &parsed.impls {
                if let Some(owner) = graph.file_of(parsed, module, self_type) {
                    edges.entry(owner).or_default().insert(path.clone());
                }
            }
        }
        for (from, targets) in &mut edges {
            targets.remove(from);
            targets.retain(|t| !graph.test_only.contains(t));
        }
        graph.edges = edges;
        graph
    }

    /// The data files that reachable code includes (`include_str!("…")`), from the crate root;
    /// their bytes enter the fingerprints once given to `set_data`.
    pub fn included_files(&self) -> BTreeSet<String> {
        self.files
            .values()
            .flat_map(|p| p.includes.iter().cloned())
            .collect()
    }

    /// The bytes of an included data file.
    pub fn set_data(&mut self, path: &str, bytes: Vec<u8>) {
        self.data.insert(path.to_string(), bytes);
    }

    /// Every file reachable from `root` (itself included), test-only files and files beyond
    /// the boundary excepted.
    pub fn reachable(&self, root: &str) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut stack = vec![root.to_string()];
        while let Some(file) = stack.pop() {
            if self.test_only.contains(&file)
                || (file != root && self.outside(&file))
                || !seen.insert(file.clone())
            {
                continue;
            }
            if let Some(targets) = self.edges.get(&file) {
                stack.extend(targets.iter().cloned());
            }
        }
        seen
    }

    /// blake3 over the path and reduced text of every file reachable from `root`, in path order.
    pub fn fingerprint(&self, root: &str) -> String {
        self.digest_of(self.reachable(root))
    }

    /// blake3 over the path and reduced text of each of `files` (and the data they include),
    /// in path order, following no edge: the pin of [`KEY_SEMANTICS`].
    pub fn digest_of(&self, files: impl IntoIterator<Item = String>) -> String {
        let files: BTreeSet<String> = files.into_iter().collect();
        let mut hasher = blake3::Hasher::new();
        for file in files {
            let Some(parsed) = self.files.get(&file) else {
                continue;
            };
            hasher.update(file.as_bytes());
            hasher.update(&[0]);
            hasher.update(parsed.normalized.as_bytes());
            hasher.update(&[0]);
            for included in &parsed.includes {
                hasher.update(included.as_bytes());
                hasher.update(&[0]);
                match self.data.get(included) {
                    Some(bytes) => hasher.update(&[1]).update(bytes),
                    None => hasher.update(&[2]),
                };
            }
        }
        hasher.finalize().to_hex().to_string()
    }

    /// The files, in path order.
    pub fn files(&self) -> impl Iterator<Item = &str> {
        self.files.keys().map(String::as_str)
    }

    /// Whether `file` is test-only code (in no fingerprint).
    pub fn is_test_only(&self, file: &str) -> bool {
        self.test_only.contains(file)
    }

    /// The file of the longest module prefix of `named` (a path written in `module` of the
    /// file `parsed`), or `None` for a path outside the crate.
    /// A name a module re-exports (`pub use a::B;` in it) leads to the file that defines it,
    /// not to the re-exporting file, which would reach everything it re-exports.
    fn file_of(&self, parsed: &Parsed, module: &[String], named: &[String]) -> Option<String> {
        let mut absolute = self.resolve(parsed, module, named, 0)?;
        let mut file = None;
        for _ in 0..8 {
            let n = (0..=absolute.len())
                .rev()
                .find(|&n| self.modules.contains_key(&absolute[..n]))?;
            let holder_file = self.modules[&absolute[..n]].clone();
            let holder_module = &absolute[..n];
            let re_exported = absolute.get(n).and_then(|name| {
                let holder = self.files.get(&holder_file)?;
                let target = holder
                    .aliases
                    .get(&(holder_module.to_vec(), name.clone()))?;
                let mut next = self.resolve(holder, holder_module, target, 0)?;
                next.extend(absolute[n + 1..].iter().cloned());
                (next != absolute).then_some(next)
            });
            file = Some(holder_file);
            match re_exported {
                Some(next) => absolute = next,
                None => break,
            }
        }
        file
    }

    fn resolve(
        &self,
        parsed: &Parsed,
        module: &[String],
        named: &[String],
        depth: usize,
    ) -> Option<Vec<String>> {
        let first = named.first()?;
        let rest = &named[1..];
        let joined = |base: &[String], tail: &[String]| {
            let mut out = base.to_vec();
            out.extend(tail.iter().cloned());
            out
        };
        match first.as_str() {
            "crate" => Some(rest.to_vec()),
            "self" => Some(joined(module, rest)),
            "super" => {
                let ups = named.iter().take_while(|s| *s == "super").count();
                let base = module.get(..module.len().checked_sub(ups)?)?;
                Some(joined(base, &named[ups..]))
            }
            _ => {
                if depth < 8
                    && let Some(target) = parsed.aliases.get(&(module.to_vec(), first.clone()))
                    && target != named
                {
                    let base = self.resolve(parsed, module, target, depth + 1)?;
                    return Some(joined(&base, rest));
                }
                let child = joined(module, std::slice::from_ref(first));
                self.modules
                    .contains_key(&child)
                    .then(|| joined(module, named))
            }
        }
    }
}

/// `src/robot/ik.rs` → `robot::ik`; `src/robot/mod.rs` → `robot`; `src/lib.rs` → the root;
/// `src/main.rs` → a module of its own.
fn module_of(path: &str) -> Option<Vec<String>> {
    let relative = path.strip_prefix("src/")?;
    let mut parts: Vec<String> = relative.split('/').map(str::to_string).collect();
    let last = parts.pop()?;
    let stem = last.strip_suffix(".rs")?;
    if parts.is_empty() && stem == "main" {
        // The binary's root: its own crate, which no library path can name.
        return Some(vec!["(binary)".to_string()]);
    }
    if !(parts.is_empty() && stem == "lib") && stem != "mod" {
        parts.push(stem.to_string());
    }
    Some(parts)
}

fn parse(path: &str, module: Vec<String>, text: &str) -> Result<Parsed, String> {
    let mut file = syn::parse_file(text).map_err(|e| {
        let at = e.span().start();
        format!("{path}: line {}, column {}: {e}", at.line, at.column + 1)
    })?;
    let mut strip = StripTests {
        module: module.clone(),
        test_children: Vec::new(),
    };
    strip.visit_file_mut(&mut file);
    let mut collect = Collect {
        module: module.clone(),
        refs: Vec::new(),
        impls: Vec::new(),
        aliases: BTreeMap::new(),
        inline_modules: Vec::new(),
        includes: Vec::new(),
    };
    collect.visit_file(&file);
    let folder = path.rsplit_once('/').map_or("", |(folder, _)| folder);
    let includes = collect
        .includes
        .iter()
        .map(|relative| normalize_path(&format!("{folder}/{relative}")))
        .collect();
    Ok(Parsed {
        module,
        normalized: without_doc_attributes(file.to_token_stream()).to_string(),
        refs: collect.refs,
        impls: collect.impls,
        aliases: collect.aliases,
        inline_modules: collect.inline_modules,
        test_children: strip.test_children,
        includes,
    })
}

/// `src/robot/../../robots/fr3.urdf` → `robots/fr3.urdf`.
fn normalize_path(path: &str) -> String {
    let mut parts: Vec<&str> = Vec::new();
    for part in path.split('/') {
        match part {
            "" | "." => {}
            ".." => {
                parts.pop();
            }
            other => parts.push(other),
        }
    }
    parts.join("/")
}

/// `#[cfg(test)]` (alone or first in `all(…)`) or `#[test]`.
fn is_test_only(attributes: &[syn::Attribute]) -> bool {
    attributes.iter().any(|a| {
        if a.path().is_ident("test") {
            return true;
        }
        if !a.path().is_ident("cfg") {
            return false;
        }
        let Ok(list) = a.meta.require_list() else {
            return false;
        };
        let tokens = list.tokens.to_string();
        tokens == "test" || tokens.starts_with("all (test")
    })
}

fn item_attributes(item: &syn::Item) -> &[syn::Attribute] {
    use syn::Item::*;
    match item {
        Const(i) => &i.attrs,
        Enum(i) => &i.attrs,
        ExternCrate(i) => &i.attrs,
        Fn(i) => &i.attrs,
        ForeignMod(i) => &i.attrs,
        Impl(i) => &i.attrs,
        Macro(i) => &i.attrs,
        Mod(i) => &i.attrs,
        Static(i) => &i.attrs,
        Struct(i) => &i.attrs,
        Trait(i) => &i.attrs,
        TraitAlias(i) => &i.attrs,
        Type(i) => &i.attrs,
        Union(i) => &i.attrs,
        Use(i) => &i.attrs,
        _ => &[],
    }
}

fn impl_item_attributes(item: &syn::ImplItem) -> &[syn::Attribute] {
    match item {
        syn::ImplItem::Const(i) => &i.attrs,
        syn::ImplItem::Fn(i) => &i.attrs,
        syn::ImplItem::Type(i) => &i.attrs,
        syn::ImplItem::Macro(i) => &i.attrs,
        _ => &[],
    }
}

/// Removes test-only items, noting test-only module declarations.
struct StripTests {
    module: Vec<String>,
    test_children: Vec<Vec<String>>,
}

impl StripTests {
    fn retain(&mut self, items: &mut Vec<syn::Item>) {
        items.retain(|item| {
            let test = is_test_only(item_attributes(item));
            if test && let syn::Item::Mod(m) = item {
                let mut child = self.module.clone();
                child.push(m.ident.to_string());
                self.test_children.push(child);
            }
            !test
        });
    }
}

impl VisitMut for StripTests {
    fn visit_file_mut(&mut self, file: &mut syn::File) {
        self.retain(&mut file.items);
        syn::visit_mut::visit_file_mut(self, file);
    }
    fn visit_item_mod_mut(&mut self, item: &mut syn::ItemMod) {
        if let Some((_, items)) = &mut item.content {
            self.module.push(item.ident.to_string());
            self.retain(items);
            syn::visit_mut::visit_item_mod_mut(self, item);
            self.module.pop();
        }
    }
    fn visit_item_impl_mut(&mut self, item: &mut syn::ItemImpl) {
        item.items
            .retain(|i| !is_test_only(impl_item_attributes(i)));
        syn::visit_mut::visit_item_impl_mut(self, item);
    }
    fn visit_block_mut(&mut self, block: &mut syn::Block) {
        block.stmts.retain(|s| match s {
            syn::Stmt::Item(item) => !is_test_only(item_attributes(item)),
            _ => true,
        });
        syn::visit_mut::visit_block_mut(self, block);
    }
}

/// Collects the paths a file names.
struct Collect {
    module: Vec<String>,
    refs: Vec<(Vec<String>, Vec<String>)>,
    impls: Vec<(Vec<String>, Vec<String>)>,
    aliases: BTreeMap<(Vec<String>, String), Vec<String>>,
    inline_modules: Vec<Vec<String>>,
    includes: Vec<String>,
}

impl Collect {
    fn use_tree(&mut self, tree: &syn::UseTree, prefix: Vec<String>) {
        let with = |prefix: &[String], name: &syn::Ident| {
            let mut p = prefix.to_vec();
            p.push(name.to_string());
            p
        };
        match tree {
            syn::UseTree::Path(p) => self.use_tree(&p.tree, with(&prefix, &p.ident)),
            syn::UseTree::Name(n) => {
                let (path, alias) = if n.ident == "self" {
                    (prefix.clone(), prefix.last().cloned())
                } else {
                    (with(&prefix, &n.ident), Some(n.ident.to_string()))
                };
                self.alias(alias, path);
            }
            syn::UseTree::Rename(r) => {
                let path = if r.ident == "self" {
                    prefix.clone()
                } else {
                    with(&prefix, &r.ident)
                };
                self.alias(Some(r.rename.to_string()), path);
            }
            syn::UseTree::Glob(_) => self.refs.push((self.module.clone(), prefix)),
            syn::UseTree::Group(g) => {
                for item in &g.items {
                    self.use_tree(item, prefix.clone());
                }
            }
        }
    }

    fn alias(&mut self, name: Option<String>, path: Vec<String>) {
        if let Some(name) = name
            && name != "_"
        {
            self.aliases
                .insert((self.module.clone(), name), path.clone());
        }
        self.refs.push((self.module.clone(), path));
    }

    /// Every `a::b::c` run of identifiers in a macro's arguments.
    fn macro_tokens(&mut self, tokens: TokenStream) {
        let mut run: Vec<String> = Vec::new();
        let mut colons = 0;
        let module = self.module.clone();
        let flush = |run: &mut Vec<String>, refs: &mut Vec<(Vec<String>, Vec<String>)>| {
            if !run.is_empty() {
                refs.push((module.clone(), std::mem::take(run)));
            }
        };
        for tree in tokens {
            match tree {
                TokenTree::Ident(ident) => {
                    if !run.is_empty() && colons != 2 {
                        flush(&mut run, &mut self.refs);
                    }
                    run.push(ident.to_string());
                    colons = 0;
                }
                TokenTree::Punct(p) if p.as_char() == ':' && !run.is_empty() && colons < 2 => {
                    colons += 1;
                }
                TokenTree::Group(group) => {
                    flush(&mut run, &mut self.refs);
                    colons = 0;
                    self.macro_tokens(group.stream());
                }
                _ => {
                    flush(&mut run, &mut self.refs);
                    colons = 0;
                }
            }
        }
        flush(&mut run, &mut self.refs);
    }
}

fn path_segments(path: &syn::Path) -> Vec<String> {
    path.segments.iter().map(|s| s.ident.to_string()).collect()
}

impl<'ast> Visit<'ast> for Collect {
    fn visit_item_mod(&mut self, item: &'ast syn::ItemMod) {
        if item.content.is_some() {
            self.module.push(item.ident.to_string());
            self.inline_modules.push(self.module.clone());
            syn::visit::visit_item_mod(self, item);
            self.module.pop();
        }
    }
    fn visit_item_use(&mut self, item: &'ast syn::ItemUse) {
        if item.leading_colon.is_none() {
            self.use_tree(&item.tree, Vec::new());
        }
    }
    /// `pub(super)`, `pub(in crate::a)`: a visibility names who may see an item, not code it
    /// runs.
    fn visit_visibility(&mut self, _: &'ast syn::Visibility) {}
    fn visit_path(&mut self, path: &'ast syn::Path) {
        if path.leading_colon.is_none() {
            self.refs.push((self.module.clone(), path_segments(path)));
        }
        syn::visit::visit_path(self, path);
    }
    fn visit_macro(&mut self, mac: &'ast syn::Macro) {
        if (mac.path.is_ident("include_str") || mac.path.is_ident("include_bytes"))
            && let Ok(literal) = syn::parse2::<syn::LitStr>(mac.tokens.clone())
        {
            self.includes.push(literal.value());
        }
        self.macro_tokens(mac.tokens.clone());
        syn::visit::visit_macro(self, mac);
    }
    /// Paths written as strings in attributes (`#[serde(default = "super::steps")]`).
    fn visit_attribute(&mut self, attribute: &'ast syn::Attribute) {
        if let syn::Meta::List(list) = &attribute.meta {
            let mut stack: Vec<TokenStream> = vec![list.tokens.clone()];
            while let Some(tokens) = stack.pop() {
                for tree in tokens {
                    match tree {
                        TokenTree::Group(g) => stack.push(g.stream()),
                        TokenTree::Literal(l) => {
                            if let Ok(text) = syn::parse_str::<syn::LitStr>(&l.to_string()) {
                                let value = text.value();
                                let segments: Vec<String> =
                                    value.split("::").map(str::to_string).collect();
                                if segments.iter().all(|s| {
                                    !s.is_empty()
                                        && s.chars().all(|c| c.is_alphanumeric() || c == '_')
                                }) {
                                    self.refs.push((self.module.clone(), segments));
                                }
                            }
                        }
                        _ => {}
                    }
                }
            }
        }
        syn::visit::visit_attribute(self, attribute);
    }
    fn visit_item_impl(&mut self, item: &'ast syn::ItemImpl) {
        if let syn::Type::Path(t) = &*item.self_ty {
            self.impls
                .push((self.module.clone(), path_segments(&t.path)));
        }
        syn::visit::visit_item_impl(self, item);
    }
}

/// The tokens without `#[doc = …]` and `#![doc = …]` (doc comments), at every depth.
fn without_doc_attributes(tokens: TokenStream) -> TokenStream {
    let trees: Vec<TokenTree> = tokens.into_iter().collect();
    let mut out = Vec::with_capacity(trees.len());
    let mut i = 0;
    while i < trees.len() {
        if let TokenTree::Punct(p) = &trees[i]
            && p.as_char() == '#'
        {
            let bang = matches!(&trees.get(i + 1), Some(TokenTree::Punct(b)) if b.as_char() == '!');
            let at = i + 1 + usize::from(bang);
            if let Some(TokenTree::Group(g)) = trees.get(at)
                && g.delimiter() == proc_macro2::Delimiter::Bracket
                && matches!(g.stream().into_iter().next(), Some(TokenTree::Ident(id)) if id == "doc")
            {
                i = at + 1;
                continue;
            }
        }
        out.push(match &trees[i] {
            TokenTree::Group(g) => {
                let mut group =
                    proc_macro2::Group::new(g.delimiter(), without_doc_attributes(g.stream()));
                group.set_span(g.span());
                TokenTree::Group(group)
            }
            other => other.clone(),
        });
        i += 1;
    }
    out.into_iter().collect()
}

// A path from this file's folder, so that build.rs, which includes this file by path, finds
// the same tests file.
#[cfg(test)]
#[path = "code_graph/tests.rs"]
mod tests;
