//! The import resolver of the layering checks: every path a source file names, resolved to a
//! module of the crate (use trees, `crate::`/`self::`/`super::` and child-module paths in code,
//! types, macro arguments and attribute strings), with re-exports followed to the module that
//! defines the item.

use std::collections::{BTreeMap, BTreeSet};
use syn::visit::Visit;

/// One path a file names, resolved to a module path of the crate.
#[derive(Clone, Debug)]
pub(super) struct Use {
    /// The module whose code names it.
    pub(super) from: Vec<String>,
    /// The crate path it names (`engine::op::Op`).
    pub(super) to: Vec<String>,
    pub(super) line: usize,
    /// Inside `#[cfg(test)]` or `#[test]` code.
    pub(super) test: bool,
}

/// What the checker knows of the crate: its modules and where its exported macros live.
pub(super) struct Crate {
    modules: BTreeSet<Vec<String>>,
    /// `#[macro_export]` macros (named at the root as `crate::name!`) → their module.
    macros: BTreeMap<String, Vec<String>>,
    /// Re-exports (`pub use x::Y;` in module `m`): `m::Y` → `x::Y`, so a path through a
    /// re-export counts as a use of the module that defines the item.
    reexports: BTreeMap<Vec<String>, Vec<String>>,
}

impl Crate {
    pub(super) fn from_files(files: &[(Vec<String>, String)]) -> Crate {
        let mut modules = BTreeSet::new();
        let mut macros = BTreeMap::new();
        for (module, text) in files {
            for prefix in 0..=module.len() {
                modules.insert(module[..prefix].to_vec());
            }
            let file = syn::parse_file(text).expect("a source file parses");
            for item in &file.items {
                if let syn::Item::Macro(m) = item
                    && m.attrs.iter().any(|a| a.path().is_ident("macro_export"))
                    && let Some(name) = &m.ident
                {
                    macros.insert(name.to_string(), module.clone());
                }
            }
        }
        let mut krate = Crate {
            modules,
            macros,
            reexports: BTreeMap::new(),
        };
        let mut reexports = BTreeMap::new();
        for (module, text) in files {
            let file = syn::parse_file(text).expect("a source file parses");
            let resolver = Resolver {
                krate: &krate,
                inline: BTreeSet::new(),
                scope: module.clone(),
                test_depth: 0,
                out: Vec::new(),
            };
            for item in &file.items {
                let syn::Item::Use(item) = item else { continue };
                if matches!(item.vis, syn::Visibility::Inherited) {
                    continue;
                }
                let mut leaves = Vec::new();
                use_leaves(&mut Vec::new(), &item.tree, &mut leaves);
                for (path, name) in leaves {
                    if let Some(target) = resolver.resolve(&path) {
                        let mut key = module.clone();
                        key.push(name);
                        reexports.insert(key, target);
                    }
                }
            }
        }
        krate.reexports = reexports;
        krate
    }

    /// `to` with re-exports replaced by what they re-export.
    fn follow(&self, mut to: Vec<String>) -> Vec<String> {
        for _ in 0..8 {
            let Some(n) = (1..=to.len())
                .rev()
                .find(|&n| self.reexports.contains_key(&to[..n]))
            else {
                break;
            };
            let mut target = self.reexports[&to[..n]].clone();
            target.extend(to[n..].iter().cloned());
            to = target;
        }
        to
    }
}

/// The leaves of a `use` tree: each path it names and the name it binds (globs aside).
fn use_leaves(prefix: &mut Vec<String>, tree: &syn::UseTree, out: &mut Vec<(Vec<String>, String)>) {
    match tree {
        syn::UseTree::Path(p) => {
            prefix.push(p.ident.to_string());
            use_leaves(prefix, &p.tree, out);
            prefix.pop();
        }
        syn::UseTree::Name(n) if n.ident == "self" => {
            if let Some(last) = prefix.last() {
                out.push((prefix.clone(), last.clone()));
            }
        }
        syn::UseTree::Name(n) => {
            let mut path = prefix.clone();
            path.push(n.ident.to_string());
            out.push((path, n.ident.to_string()));
        }
        syn::UseTree::Rename(r) => {
            let mut path = prefix.clone();
            path.push(r.ident.to_string());
            out.push((path, r.rename.to_string()));
        }
        syn::UseTree::Glob(_) => {}
        syn::UseTree::Group(g) => {
            for tree in &g.items {
                use_leaves(prefix, tree, out);
            }
        }
    }
}

/// Resolves the paths of one file. `scope` is the module of the code being visited (a file's
/// module, deeper inside inline `mod x { … }`).
struct Resolver<'a> {
    krate: &'a Crate,
    /// Inline modules of this file (their full paths), found before resolving.
    inline: BTreeSet<Vec<String>>,
    scope: Vec<String>,
    test_depth: usize,
    out: Vec<Use>,
}

fn is_test_attr(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("test")
            || (a.path().is_ident("cfg")
                && a.meta.require_list().is_ok_and(|l| {
                    l.tokens
                        .to_string()
                        .split(|c: char| !c.is_alphanumeric() && c != '_')
                        .any(|w| w == "test")
                }))
    })
}

impl Resolver<'_> {
    fn is_module(&self, path: &[String]) -> bool {
        self.krate.modules.contains(path) || self.inline.contains(path)
    }

    /// The crate path `segments` names from the current scope, or `None` when it names
    /// something outside the crate (std, a dependency) or a local item.
    fn resolve(&self, segments: &[String]) -> Option<Vec<String>> {
        let first = segments.first()?;
        match first.as_str() {
            "crate" => Some(segments[1..].to_vec()),
            "self" | "super" => {
                let mut at = self.scope.clone();
                let mut rest = segments;
                if rest[0] == "self" {
                    rest = &rest[1..];
                }
                while rest.first().is_some_and(|s| s == "super") {
                    at.pop()?;
                    rest = &rest[1..];
                }
                at.extend(rest.iter().cloned());
                Some(at)
            }
            _ => {
                // A child module named without `self::` (2018 paths), in code or in a `use`.
                let mut child = self.scope.clone();
                child.push(first.clone());
                self.is_module(&child).then(|| {
                    child.extend(segments[1..].iter().cloned());
                    child
                })
            }
        }
    }

    fn record(&mut self, segments: &[String], line: usize) {
        let Some(mut to) = self.resolve(segments) else {
            return;
        };
        // `crate::name!` of a `#[macro_export]` macro lives in the module that defines it.
        if to.len() == 1
            && let Some(module) = self.krate.macros.get(&to[0])
        {
            to = module.clone();
        }
        let to = self.krate.follow(to);
        self.out.push(Use {
            from: self.scope.clone(),
            to,
            line,
            test: self.test_depth > 0,
        });
    }

    /// Every leaf of a `use` tree as a full path (`*` and renames end at their module).
    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree);
                prefix.pop();
            }
            // `use a::b::{self}` names `a::b`.
            syn::UseTree::Name(n) if n.ident == "self" => {
                self.record(&prefix.clone(), n.ident.span().start().line);
            }
            syn::UseTree::Name(n) => {
                prefix.push(n.ident.to_string());
                self.record(&prefix.clone(), n.ident.span().start().line);
                prefix.pop();
            }
            syn::UseTree::Rename(r) => {
                prefix.push(r.ident.to_string());
                self.record(&prefix.clone(), r.ident.span().start().line);
                prefix.pop();
            }
            syn::UseTree::Glob(g) => {
                if !prefix.is_empty() {
                    self.record(&prefix.clone(), g.star_token.spans[0].start().line);
                }
            }
            syn::UseTree::Group(g) => {
                for tree in &g.items {
                    self.use_tree(prefix, tree);
                }
            }
        }
    }

    /// Paths in a macro's tokens: every `a::b::c` run of identifiers.
    fn tokens(&mut self, tokens: proc_macro2::TokenStream, in_attribute: bool) {
        use proc_macro2::TokenTree;
        let trees: Vec<TokenTree> = tokens.into_iter().collect();
        let mut i = 0;
        while i < trees.len() {
            match &trees[i] {
                TokenTree::Group(g) => {
                    self.tokens(g.stream(), in_attribute);
                    i += 1;
                }
                TokenTree::Ident(first) => {
                    let line = first.span().start().line;
                    let mut segments = vec![first.to_string()];
                    let mut j = i + 1;
                    while let (
                        Some(TokenTree::Punct(a)),
                        Some(TokenTree::Punct(b)),
                        Some(TokenTree::Ident(next)),
                    ) = (trees.get(j), trees.get(j + 1), trees.get(j + 2))
                    {
                        if a.as_char() != ':' || b.as_char() != ':' {
                            break;
                        }
                        segments.push(next.to_string());
                        j += 3;
                    }
                    if segments.len() > 1 {
                        self.record(&segments, line);
                    }
                    i = j;
                }
                TokenTree::Literal(literal) => {
                    if in_attribute {
                        self.literal_path(literal);
                    }
                    i += 1;
                }
                TokenTree::Punct(_) => i += 1,
            }
        }
    }

    /// A string literal holding a path, as in `#[serde(default = "crate::x::y")]`.
    fn literal_path(&mut self, literal: &proc_macro2::Literal) {
        let Ok(syn::Lit::Str(text)) = syn::parse_str::<syn::Lit>(&literal.to_string()) else {
            return;
        };
        if let Ok(path) = syn::parse_str::<syn::Path>(&text.value())
            && path.segments.len() > 1
        {
            let segments: Vec<String> = path.segments.iter().map(|s| s.ident.to_string()).collect();
            self.record(&segments, literal.span().start().line);
        }
    }
}

/// The attributes of an item of any kind.
fn item_attrs(item: &syn::Item) -> &[syn::Attribute] {
    use syn::Item;
    match item {
        Item::Const(i) => &i.attrs,
        Item::Enum(i) => &i.attrs,
        Item::ExternCrate(i) => &i.attrs,
        Item::Fn(i) => &i.attrs,
        Item::ForeignMod(i) => &i.attrs,
        Item::Impl(i) => &i.attrs,
        Item::Macro(i) => &i.attrs,
        Item::Mod(i) => &i.attrs,
        Item::Static(i) => &i.attrs,
        Item::Struct(i) => &i.attrs,
        Item::Trait(i) => &i.attrs,
        Item::TraitAlias(i) => &i.attrs,
        Item::Type(i) => &i.attrs,
        Item::Union(i) => &i.attrs,
        Item::Use(i) => &i.attrs,
        _ => &[],
    }
}

impl<'ast> Visit<'ast> for Resolver<'_> {
    fn visit_item(&mut self, item: &'ast syn::Item) {
        let test = is_test_attr(item_attrs(item));
        self.test_depth += usize::from(test);
        syn::visit::visit_item(self, item);
        self.test_depth -= usize::from(test);
    }

    fn visit_item_use(&mut self, item: &'ast syn::ItemUse) {
        self.use_tree(&mut Vec::new(), &item.tree);
    }

    fn visit_item_mod(&mut self, item: &'ast syn::ItemMod) {
        for attr in &item.attrs {
            self.visit_attribute(attr);
        }
        if let Some((_, items)) = &item.content {
            self.scope.push(item.ident.to_string());
            for item in items {
                self.visit_item(item);
            }
            self.scope.pop();
        }
    }

    fn visit_path(&mut self, path: &'ast syn::Path) {
        if path.segments.len() > 1 {
            let segments: Vec<String> = path.segments.iter().map(|s| s.ident.to_string()).collect();
            let line = path.segments[0].ident.span().start().line;
            if path.leading_colon.is_none() {
                self.record(&segments, line);
            }
        }
        syn::visit::visit_path(self, path);
    }

    fn visit_macro(&mut self, mac: &'ast syn::Macro) {
        self.visit_path(&mac.path);
        self.tokens(mac.tokens.clone(), false);
    }

    fn visit_attribute(&mut self, attr: &'ast syn::Attribute) {
        if let syn::Meta::List(list) = &attr.meta {
            self.tokens(list.tokens.clone(), true);
        } else if let syn::Meta::NameValue(nv) = &attr.meta
            && let syn::Expr::Lit(syn::ExprLit {
                lit: syn::Lit::Str(s),
                ..
            }) = &nv.value
            && !attr.path().is_ident("doc")
        {
            self.literal_path(&s.token());
        }
    }
}

/// Inline modules (`mod x { … }`) of a file, as full module paths.
fn inline_modules(module: &[String], file: &syn::File) -> BTreeSet<Vec<String>> {
    struct Inline(Vec<String>, BTreeSet<Vec<String>>);
    impl<'ast> Visit<'ast> for Inline {
        fn visit_item_mod(&mut self, item: &'ast syn::ItemMod) {
            if item.content.is_some() {
                self.0.push(item.ident.to_string());
                self.1.insert(self.0.clone());
                syn::visit::visit_item_mod(self, item);
                self.0.pop();
            }
        }
    }
    let mut inline = Inline(module.to_vec(), BTreeSet::new());
    inline.visit_file(file);
    inline.1
}

/// Every crate path the source of module `module` names.
pub(super) fn uses_in(krate: &Crate, module: &[String], text: &str) -> Vec<Use> {
    let file = syn::parse_file(text).expect("a source file parses");
    let mut resolver = Resolver {
        krate,
        inline: inline_modules(module, &file),
        scope: module.to_vec(),
        test_depth: 0,
        out: Vec::new(),
    };
    resolver.visit_file(&file);
    resolver.out
}
