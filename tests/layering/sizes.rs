//! The size rules of the layering checks: files over [`MAX_FILE_LINES`] lines and functions
//! (free, in `impl` blocks, default trait methods) over [`MAX_FN_LINES`].

use super::{MAX_FILE_LINES, MAX_FN_LINES};
use syn::visit::Visit;

/// Files over [`MAX_FILE_LINES`] and functions over [`MAX_FN_LINES`] in `text`.
pub(super) fn oversized(path: &str, text: &str) -> Vec<String> {
    struct Fns<'a>(&'a str, Vec<String>);
    impl Fns<'_> {
        fn check(&mut self, name: &syn::Ident, first: usize, last: usize) {
            let lines = last + 1 - first;
            if lines > MAX_FN_LINES {
                self.1
                    .push(format!("{}:{first}: fn {name} is {lines} lines", self.0));
            }
        }
    }
    impl<'ast> Visit<'ast> for Fns<'_> {
        fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
            let first = f.sig.fn_token.span.start().line;
            self.check(
                &f.sig.ident,
                first,
                f.block.brace_token.span.close().end().line,
            );
            syn::visit::visit_item_fn(self, f);
        }
        fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
            let first = f.sig.fn_token.span.start().line;
            self.check(
                &f.sig.ident,
                first,
                f.block.brace_token.span.close().end().line,
            );
            syn::visit::visit_impl_item_fn(self, f);
        }
        fn visit_trait_item_fn(&mut self, f: &'ast syn::TraitItemFn) {
            if let Some(block) = &f.default {
                let first = f.sig.fn_token.span.start().line;
                self.check(
                    &f.sig.ident,
                    first,
                    block.brace_token.span.close().end().line,
                );
            }
            syn::visit::visit_trait_item_fn(self, f);
        }
    }
    let mut found = Vec::new();
    let lines = text.lines().count();
    if lines > MAX_FILE_LINES {
        found.push(format!("{path}: {lines} lines"));
    }
    let file = syn::parse_file(text).expect("a source file parses");
    let mut fns = Fns(path, Vec::new());
    fns.visit_file(&file);
    found.extend(fns.1);
    found
}
