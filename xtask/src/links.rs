//! `cargo xtask links`, and the `links` line of `cargo xtask test`: every local link and image in
//! the project's Markdown files must resolve.
//!
//! The files are those git tracks (`git ls-files '*.md'`), or without git every `*.md` under the
//! workspace but `target/`, `node_modules/` and hidden folders. In each, every inline link
//! `[text](target)` and image `![alt](target)` outside fenced code blocks and code spans is
//! checked, unless its target has a scheme (`https:`, `mailto:`, ...) or is protocol-relative
//! (`//host`). A local `path#anchor` needs `path` (relative to the file, from the workspace root
//! when it starts with `/`, the file itself when empty) to exist, as a file or a folder; when it
//! is a Markdown file and there is an anchor, the anchor must be one that GitHub gives that file:
//! a heading's slug (lowercased; characters other than letters, digits, spaces, hyphens and
//! underscores dropped; spaces made hyphens; a repeated slug suffixed -1, -2, ...) or an explicit
//! `id="..."` / `<a name="...">`.
//!
//! Not covered: reference-style links (`[text][label]`), autolinks (`<https://...>`), raw HTML
//! `href`/`src`, setext (underlined) headings and anchors into files other than Markdown; links
//! in indented code blocks, HTML comments and fences inside block quotes are checked as text.

use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};
use std::process::Command;

/// A link that does not resolve: where it is, what it points at, and why it fails.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Broken {
    /// The Markdown file, relative to the workspace root, with `/` separators.
    pub file: String,
    /// 1-based line of the link's target.
    pub line: usize,
    pub target: String,
    pub why: String,
}

impl std::fmt::Display for Broken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}: {} ({})", self.file, self.line, self.target, self.why)
    }
}

/// What a check of a set of files found.
#[derive(Debug, Default)]
pub struct Report {
    pub files: usize,
    /// Local links and images checked.
    pub local: usize,
    /// Links with a scheme, not checked.
    pub external: usize,
    pub broken: Vec<Broken>,
}

/// `cargo xtask links`: check every Markdown file under `root`, print each broken link as
/// `file:line: target (why)` and a summary line; true when every local link resolves.
pub fn run(root: &Path) -> Result<bool, String> {
    let files = markdown_files(root)?;
    let report = check(&Disk { root: root.to_path_buf() }, &files);
    for b in &report.broken {
        println!("{b}");
    }
    let (n, f) = (report.local, report.files);
    if report.broken.is_empty() {
        println!("links: {n} local links in {f} Markdown files, all resolve ({} external not checked)", report.external);
        Ok(true)
    } else {
        println!("links: {} of {n} local links in {f} Markdown files broken", report.broken.len());
        Ok(false)
    }
}

/// The Markdown files to check, relative to `root` with `/` separators, sorted: git's tracked
/// ones still on disk, else a walk of the tree.
pub fn markdown_files(root: &Path) -> Result<Vec<String>, String> {
    let git = Command::new("git").arg("-C").arg(root).args(["ls-files", "-z", "--", "*.md"]).output();
    let mut files: Vec<String> = match git {
        Ok(o) if o.status.success() => {
            String::from_utf8_lossy(&o.stdout).split('\0').filter(|p| !p.is_empty() && root.join(p).is_file()).map(str::to_string).collect()
        }
        _ => {
            let mut found = Vec::new();
            walk(root, root, &mut found).map_err(|e| format!("walking {}: {e}", root.display()))?;
            found
        }
    };
    files.sort();
    files.dedup();
    Ok(files)
}

fn walk(root: &Path, dir: &Path, found: &mut Vec<String>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        let kind = entry.file_type()?;
        if kind.is_dir() {
            if !(name.starts_with('.') || name == "target" || name == "node_modules") {
                walk(root, &path, found)?;
            }
        } else if kind.is_file() && name.ends_with(".md") {
            if let Ok(rel) = path.strip_prefix(root) {
                found.push(rel.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/"));
            }
        }
    }
    Ok(())
}

/// What a path names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    File,
    Dir,
}

/// The files a check reads: the disk, or in the tests a few strings.
trait Tree {
    /// `path` is relative to the root, normalised (no `.` or `..`); empty is the root.
    fn kind(&self, path: &Path) -> Option<Kind>;
    fn read(&self, path: &Path) -> Option<String>;
}

struct Disk {
    root: PathBuf,
}

impl Tree for Disk {
    fn kind(&self, path: &Path) -> Option<Kind> {
        let m = std::fs::metadata(self.root.join(path)).ok()?;
        Some(if m.is_dir() { Kind::Dir } else { Kind::File })
    }
    fn read(&self, path: &Path) -> Option<String> {
        std::fs::read_to_string(self.root.join(path)).ok()
    }
}

/// Check `files` (relative to the tree's root).
fn check(tree: &dyn Tree, files: &[String]) -> Report {
    let mut report = Report { files: files.len(), ..Report::default() };
    let mut anchors_of: HashMap<PathBuf, HashSet<String>> = HashMap::new();
    for file in files {
        let Some(text) = tree.read(Path::new(file)) else {
            report.broken.push(Broken { file: file.clone(), line: 0, target: String::new(), why: "cannot read the file".into() });
            continue;
        };
        for link in links(&text) {
            if is_external(&link.target) {
                report.external += 1;
                continue;
            }
            report.local += 1;
            if let Some(why) = check_link(tree, file, &text, &link.target, &mut anchors_of) {
                report.broken.push(Broken { file: file.clone(), line: link.line, target: link.target, why });
            }
        }
    }
    report
}

/// Why the local `target` of a link in `file` (whose text is `text`) does not resolve, if it
/// does not.
fn check_link(tree: &dyn Tree, file: &str, text: &str, target: &str, anchors_of: &mut HashMap<PathBuf, HashSet<String>>) -> Option<String> {
    if target.is_empty() {
        return Some("empty target".into());
    }
    let (path, anchor) = match target.split_once('#') {
        Some((p, a)) => (p, Some(percent_decode(a))),
        None => (target, None),
    };
    // A query (`?plain=1`) does not name a file; its anchor is then a line's (`#L3`), not checked.
    let (path, query) = path.split_once('?').map_or((path, false), |(p, _)| (p, true));
    let path = percent_decode(path);
    let resolved = if path.is_empty() {
        PathBuf::from(file)
    } else {
        let joined = match path.strip_prefix('/') {
            Some(from_root) => PathBuf::from(from_root),
            None => Path::new(file).parent().unwrap_or(Path::new("")).join(&path),
        };
        match normalise(&joined) {
            Some(p) => p,
            None => return Some("outside the repository".into()),
        }
    };
    let kind = if path.is_empty() { Some(Kind::File) } else { tree.kind(&resolved) };
    let Some(kind) = kind else {
        return Some(format!("no such file: {}", slashed(&resolved)));
    };
    let anchor = anchor.filter(|a| !a.is_empty())?;
    let is_markdown = !query && kind == Kind::File && resolved.extension().is_some_and(|e| e == "md" || e == "markdown");
    if !is_markdown {
        return None;
    }
    let anchors = anchors_of.entry(resolved.clone()).or_insert_with(|| {
        let own = if path.is_empty() { Some(text.to_string()) } else { tree.read(&resolved) };
        own.map(|t| anchors(&t)).unwrap_or_default()
    });
    if anchors.contains(&anchor) {
        return None;
    }
    let lower = anchor.to_lowercase();
    let hint = if lower != anchor && anchors.contains(&lower) { format!("; #{lower} exists") } else { String::new() };
    Some(format!("no heading or anchor #{anchor} in {}{hint}", slashed(&resolved)))
}

/// `p` with `.` and `..` resolved lexically; `None` when it climbs above the root.
fn normalise(p: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::Normal(n) => out.push(n),
            Component::RootDir | Component::Prefix(_) => {}
        }
    }
    Some(out)
}

fn slashed(p: &Path) -> String {
    let s = p.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>().join("/");
    if s.is_empty() {
        ".".into()
    } else {
        s
    }
}

/// A target with a URI scheme (`https:`, `mailto:`, ...) or protocol-relative (`//host`).
fn is_external(target: &str) -> bool {
    if target.starts_with("//") {
        return true;
    }
    let Some((scheme, _)) = target.split_once(':') else { return false };
    let mut chars = scheme.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic()) && chars.all(|c| c.is_ascii_alphanumeric() || matches!(c, '+' | '-' | '.'))
}

/// `%XX` escapes decoded (invalid ones kept as written).
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

// ---------- the Markdown ----------

/// An inline link or image: its target as written (escapes removed) and its 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Link {
    line: usize,
    target: String,
}

/// A fence's opening: its character and length, if `line` opens or closes one.
fn fence(line: &str) -> Option<(u8, usize)> {
    let t = line.trim_start().as_bytes();
    let c = *t.first()?;
    if c != b'`' && c != b'~' {
        return None;
    }
    let n = t.iter().take_while(|&&b| b == c).count();
    (n >= 3).then_some((c, n))
}

/// The lines of `text` outside fenced code blocks, grouped into blocks (runs of non-blank lines),
/// each line with its 0-based number.
fn blocks(text: &str) -> Vec<Vec<(usize, &str)>> {
    let mut out = Vec::new();
    let mut block: Vec<(usize, &str)> = Vec::new();
    let mut open: Option<(u8, usize)> = None;
    for (n, line) in text.lines().enumerate() {
        if let Some((c, len)) = open {
            // A closing fence: the same character, at least as many, nothing after.
            if fence(line).is_some_and(|(c2, len2)| c2 == c && len2 >= len) && line.trim().bytes().all(|b| b == c) {
                open = None;
            }
            continue;
        }
        if let Some((c, len)) = fence(line) {
            // A backtick fence's info string has no backticks.
            let info = &line.trim_start()[len..];
            if c == b'~' || !info.contains('`') {
                open = Some((c, len));
                out.push(std::mem::take(&mut block));
                continue;
            }
        }
        if line.trim().is_empty() {
            out.push(std::mem::take(&mut block));
        } else {
            block.push((n, line));
        }
    }
    out.push(block);
    out.retain(|b| !b.is_empty());
    out
}

/// `s` with its code spans (a run of backticks to the next run of as many) blanked to spaces,
/// newlines kept, so that byte offsets still match.
fn blank_code_spans(s: &str) -> Vec<u8> {
    let mut b = s.as_bytes().to_vec();
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'\\' {
            i += 2;
            continue;
        }
        if b[i] != b'`' {
            i += 1;
            continue;
        }
        let n = b[i..].iter().take_while(|&&c| c == b'`').count();
        let mut j = i + n;
        let mut close = None;
        while j < b.len() {
            if b[j] == b'`' {
                let m = b[j..].iter().take_while(|&&c| c == b'`').count();
                if m == n {
                    close = Some(j + m);
                    break;
                }
                j += m;
            } else {
                j += 1;
            }
        }
        match close {
            Some(end) => {
                for c in &mut b[i..end] {
                    if *c != b'\n' {
                        *c = b' ';
                    }
                }
                i = end;
            }
            // No closing run: the backticks are text.
            None => i += n,
        }
    }
    b
}

/// The inline links and images of `text` outside fenced code and code spans.
fn links(text: &str) -> Vec<Link> {
    let mut out = Vec::new();
    for block in blocks(text) {
        let joined = block.iter().map(|(_, l)| *l).collect::<Vec<_>>().join("\n");
        let b = blank_code_spans(&joined);
        let line_of = |pos: usize| block[b[..pos].iter().filter(|&&c| c == b'\n').count()].0 + 1;
        let mut i = 0;
        while i < b.len() {
            match b[i] {
                b'\\' => i += 2,
                b'[' => {
                    if let Some(close) = closing_bracket(&b, i) {
                        if b.get(close + 1) == Some(&b'(') {
                            if let Some(target) = destination(&b, close + 2) {
                                out.push(Link { line: line_of(close + 1), target });
                            }
                        }
                    }
                    // On from inside the text: an image inside a link is a link of its own.
                    i += 1;
                }
                _ => i += 1,
            }
        }
    }
    out
}

/// The `]` that closes the `[` at `open`, brackets nested, escapes skipped.
fn closing_bracket(b: &[u8], open: usize) -> Option<usize> {
    let mut depth = 0usize;
    let mut i = open;
    while i < b.len() {
        match b[i] {
            b'\\' => i += 1,
            b'[' => depth += 1,
            b']' => {
                depth -= 1;
                if depth == 0 {
                    return Some(i);
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

/// The destination of a link whose `(` ends just before `start`: `<...>` or a run without
/// spaces (parentheses balanced), then an optional title, then `)`. `None` if it is not one.
fn destination(b: &[u8], start: usize) -> Option<String> {
    let skip_ws = |mut i: usize| {
        while i < b.len() && b[i].is_ascii_whitespace() {
            i += 1;
        }
        i
    };
    let mut i = skip_ws(start);
    let mut dest = Vec::new();
    if b.get(i) == Some(&b'<') {
        i += 1;
        loop {
            match *b.get(i)? {
                b'>' => break,
                b'\n' | b'<' => return None,
                b'\\' if i + 1 < b.len() && b[i + 1].is_ascii_punctuation() => {
                    dest.push(b[i + 1]);
                    i += 2;
                    continue;
                }
                c => dest.push(c),
            }
            i += 1;
        }
        i += 1;
    } else {
        let mut depth = 0usize;
        while i < b.len() && !b[i].is_ascii_whitespace() && !b[i].is_ascii_control() {
            match b[i] {
                b'\\' if i + 1 < b.len() && b[i + 1].is_ascii_punctuation() => {
                    dest.push(b[i + 1]);
                    i += 2;
                    continue;
                }
                b'(' => depth += 1,
                b')' if depth == 0 => break,
                b')' => depth -= 1,
                _ => {}
            }
            dest.push(b[i]);
            i += 1;
        }
        if depth != 0 {
            return None;
        }
    }
    let after_dest = i;
    i = skip_ws(i);
    if i > after_dest {
        if let Some(&q) = b.get(i).filter(|&&q| matches!(q, b'"' | b'\'' | b'(')) {
            let end = if q == b'(' { b')' } else { q };
            i += 1;
            while *b.get(i)? != end {
                i += if b[i] == b'\\' { 2 } else { 1 };
            }
            i = skip_ws(i + 1);
        }
    }
    (b.get(i) == Some(&b')')).then(|| String::from_utf8_lossy(&dest).into_owned())
}

/// The anchors GitHub gives a Markdown file: its headings' slugs, repeats suffixed, and the
/// `id`s and `<a name>`s of its HTML.
fn anchors(text: &str) -> HashSet<String> {
    let mut seen = HashSet::new();
    let mut bases: HashMap<String, usize> = HashMap::new();
    for block in blocks(text) {
        for (_, line) in &block {
            let Some(h) = heading(line) else { continue };
            let base = slug(&h);
            // The first keeps the slug; each repeat takes the next free -N.
            let mut s = base.clone();
            let n = bases.entry(base.clone()).or_insert(0);
            while seen.contains(&s) {
                *n += 1;
                s = format!("{base}-{n}");
            }
            seen.insert(s);
        }
        let joined = block.iter().map(|(_, l)| *l).collect::<Vec<_>>().join("\n");
        let b = blank_code_spans(&joined);
        seen.extend(html_anchors(&String::from_utf8_lossy(&b)));
    }
    seen
}

/// An ATX heading's text (`## Text ##` -> `Text`), if `line` is one.
fn heading(line: &str) -> Option<String> {
    let indent = line.len() - line.trim_start_matches(' ').len();
    if indent > 3 {
        return None;
    }
    let t = &line[indent..];
    let level = t.bytes().take_while(|&b| b == b'#').count();
    if !(1..=6).contains(&level) {
        return None;
    }
    let rest = &t[level..];
    if !(rest.is_empty() || rest.starts_with([' ', '\t'])) {
        return None;
    }
    let mut h = rest.trim();
    // A closing run of #s, after a space (or the whole text).
    let stripped = h.trim_end_matches('#');
    if stripped.is_empty() || stripped.ends_with([' ', '\t']) {
        h = stripped.trim_end();
    }
    Some(h.to_string())
}

/// GitHub's anchor for a heading: its text as rendered (code spans' contents, links' texts,
/// emphasis and HTML tags gone), lowercased, characters other than letters, digits, spaces,
/// hyphens and underscores dropped, spaces made hyphens.
pub fn slug(heading: &str) -> String {
    rendered(heading)
        .trim()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_alphanumeric() || matches!(c, ' ' | '-' | '_'))
        .map(|c| if c == ' ' { '-' } else { c })
        .collect()
}

/// The text a heading's inline Markdown renders to, near enough for its slug: code spans' text
/// kept verbatim, links and images down to their text, HTML tags dropped, `_` that marks
/// emphasis dropped, backslash escapes resolved. (`*` and `~` go with the other punctuation.)
fn rendered(h: &str) -> String {
    let c: Vec<char> = h.chars().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < c.len() {
        match c[i] {
            '\\' if i + 1 < c.len() && c[i + 1].is_ascii_punctuation() => {
                out.push(c[i + 1]);
                i += 2;
            }
            '`' => {
                let n = c[i..].iter().take_while(|&&x| x == '`').count();
                let close = (i + n..c.len()).find(|&j| c[j..].iter().take_while(|&&x| x == '`').count() == n && (j == 0 || c[j - 1] != '`'));
                match close {
                    Some(j) => {
                        let inner: String = c[i + n..j].iter().collect();
                        // One space each side is stripped when both are there and it is not all spaces.
                        let inner = if inner.len() >= 2 && inner.starts_with(' ') && inner.ends_with(' ') && !inner.trim().is_empty() {
                            inner[1..inner.len() - 1].to_string()
                        } else {
                            inner
                        };
                        out.push_str(&inner);
                        i = j + n;
                    }
                    None => {
                        out.extend(&c[i..i + n]);
                        i += n;
                    }
                }
            }
            '<' if c.get(i + 1).is_some_and(|x| x.is_ascii_alphabetic() || *x == '/') => match c[i..].iter().position(|&x| x == '>') {
                Some(end) => i += end + 1,
                None => {
                    out.push('<');
                    i += 1;
                }
            },
            // `](url)`: the link's text stays, its destination goes.
            ']' if c.get(i + 1) == Some(&'(') => match c[i + 2..].iter().position(|&x| x == ')') {
                Some(end) => i += end + 3,
                None => {
                    out.push(']');
                    i += 1;
                }
            },
            '_' => {
                let n = c[i..].iter().take_while(|&&x| x == '_').count();
                let before = if i == 0 { None } else { Some(c[i - 1]) };
                let after = c.get(i + n).copied();
                let word = |x: Option<char>| x.is_some_and(char::is_alphanumeric);
                // Inside a word (snake_case) it is text; at a word's edge it marks emphasis.
                if word(before) && word(after) {
                    out.extend(&c[i..i + n]);
                }
                i += n;
            }
            x => {
                out.push(x);
                i += 1;
            }
        }
    }
    out
}

/// The values of `id="..."` in any HTML tag and of `name="..."` in `<a>` tags of `text`.
fn html_anchors(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(open) = rest.find('<') {
        rest = &rest[open + 1..];
        let Some(end) = rest.find('>') else { break };
        let tag = &rest[..end];
        let name: String = tag.chars().take_while(char::is_ascii_alphanumeric).collect();
        if name.is_empty() {
            continue;
        }
        let is_a = name.eq_ignore_ascii_case("a");
        let mut attrs = &tag[name.len()..];
        while let Some(eq) = attrs.find('=') {
            let key = attrs[..eq].trim_end().rsplit(|c: char| c.is_ascii_whitespace()).next().unwrap_or("");
            let value_etc = attrs[eq + 1..].trim_start();
            let (value, after) = match value_etc.chars().next() {
                Some(q @ ('"' | '\'')) => match value_etc[1..].find(q) {
                    Some(e) => (&value_etc[1..1 + e], &value_etc[e + 2..]),
                    None => (&value_etc[1..], ""),
                },
                _ => {
                    let e = value_etc.find(|c: char| c.is_ascii_whitespace()).unwrap_or(value_etc.len());
                    (&value_etc[..e], &value_etc[e..])
                }
            };
            if key.eq_ignore_ascii_case("id") || (is_a && key.eq_ignore_ascii_case("name")) {
                out.push(value.to_string());
            }
            attrs = after;
        }
        rest = &rest[end..];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    /// A few files as strings.
    struct Strings(BTreeMap<PathBuf, String>);

    impl Tree for Strings {
        fn kind(&self, path: &Path) -> Option<Kind> {
            if self.0.contains_key(path) {
                Some(Kind::File)
            } else if path.as_os_str().is_empty() || self.0.keys().any(|k| k.starts_with(path)) {
                Some(Kind::Dir)
            } else {
                None
            }
        }
        fn read(&self, path: &Path) -> Option<String> {
            self.0.get(path).cloned()
        }
    }

    /// The broken links of the first of `files` (path, text), as `line: target (why)`.
    fn broken(files: &[(&str, &str)]) -> Vec<String> {
        let tree = Strings(files.iter().map(|(p, t)| (PathBuf::from(p), t.to_string())).collect());
        let report = check(&tree, &[files[0].0.to_string()]);
        report.broken.iter().map(|b| format!("{}: {} ({})", b.line, b.target, b.why)).collect()
    }

    const GUIDE: &str = "# Guide\n\n## Drive the rig\n\ntext\n\n## Setup\n\n## Setup\n\n## `catheter bench`\n";

    #[test]
    fn a_good_link_resolves() {
        let readme = "See [the guide](docs/guide.md), [driving](docs/guide.md#drive-the-rig),\nthe [docs](docs/) and ![a plot](docs/guide.md).\n";
        assert_eq!(broken(&[("README.md", readme), ("docs/guide.md", GUIDE)]), Vec::<String>::new());
        let up = "[back](../README.md#top) and [here](#guide)\n";
        assert_eq!(broken(&[("docs/guide.md", &format!("# Guide\n{up}")), ("README.md", "# Top\n")]), Vec::<String>::new());
    }

    #[test]
    fn a_missing_file_is_reported() {
        let readme = "# R\n\nline two\nsee [the rig](docs/rig.md) and ![plot](docs/plot.png)\n";
        assert_eq!(
            broken(&[("README.md", readme), ("docs/guide.md", GUIDE)]),
            ["4: docs/rig.md (no such file: docs/rig.md)", "4: docs/plot.png (no such file: docs/plot.png)"]
        );
        assert_eq!(broken(&[("README.md", "[x](../../etc/passwd)")]), ["1: ../../etc/passwd (outside the repository)"]);
    }

    #[test]
    fn a_missing_anchor_is_reported() {
        let readme = "[a](docs/guide.md#drive-the-rig)\n[b](docs/guide.md#what-is-not-met)\n[c](#nowhere)\n";
        assert_eq!(
            broken(&[("README.md", readme), ("docs/guide.md", GUIDE)]),
            [
                "2: docs/guide.md#what-is-not-met (no heading or anchor #what-is-not-met in docs/guide.md)",
                "3: #nowhere (no heading or anchor #nowhere in README.md)"
            ]
        );
    }

    #[test]
    fn a_repeated_heading_takes_a_numbered_anchor() {
        let readme = "[first](docs/guide.md#setup) [second](docs/guide.md#setup-1) [third](docs/guide.md#setup-2)\n";
        assert_eq!(broken(&[("README.md", readme), ("docs/guide.md", GUIDE)]), ["1: docs/guide.md#setup-2 (no heading or anchor #setup-2 in docs/guide.md)"]);
        let a = anchors("# A\n## A\n## A\n");
        assert!(a.contains("a") && a.contains("a-1") && a.contains("a-2"));
    }

    #[test]
    fn links_in_code_fences_and_spans_are_ignored() {
        let md = "# T\n\n```sh\n[not a link](missing.md)\n## Not a heading\n```\n\n  ~~~\n  [nor](this.md)\n  ~~~\n\nA span `[x](gone.md)` and ``[y](`gone.md`)``.\n[z](#not-a-heading)\n";
        assert_eq!(links(md), [Link { line: 13, target: "#not-a-heading".into() }]);
        assert_eq!(broken(&[("a.md", md)]), ["13: #not-a-heading (no heading or anchor #not-a-heading in a.md)"]);
    }

    #[test]
    fn external_links_are_not_checked() {
        let md = "[w](https://example.com/x.md#y) [m](mailto:a@b.c) [f](ftp://h/x) [p](//host/x)\n[local](gone.md)\n";
        let tree = Strings([(PathBuf::from("a.md"), md.to_string())].into());
        let report = check(&tree, &["a.md".into()]);
        assert_eq!((report.external, report.local, report.broken.len()), (4, 1, 1));
    }

    #[test]
    fn headings_slug_as_github_does() {
        assert_eq!(slug("`catheter bench`"), "catheter-bench");
        assert_eq!(slug("Proof on withheld effects: `catheter diagnose-bench`"), "proof-on-withheld-effects-catheter-diagnose-bench");
        assert_eq!(slug("Why does it miss on the rig?"), "why-does-it-miss-on-the-rig");
        assert_eq!(slug("Against the goals, and why"), "against-the-goals-and-why");
        assert_eq!(slug("The twin's flip-flop (found through this model)"), "the-twins-flip-flop-found-through-this-model");
        assert_eq!(slug("Sim to real: A - B"), "sim-to-real-a---b");
        assert_eq!(slug("snake_case and _emphasis_ and **bold**"), "snake_case-and-emphasis-and-bold");
        assert_eq!(slug("A [link](x.md) and <em>html</em>"), "a-link-and-html");
        assert_eq!(slug("Größe 1.5"), "größe-15");
        assert_eq!(heading("## `catheter bench` ##"), Some("`catheter bench`".into()));
        assert_eq!(heading("#hashtag"), None);
        assert_eq!(heading("    # indented code"), None);
        let md = "## `catheter bench`\n\n[b](#catheter-bench)\n";
        assert_eq!(broken(&[("a.md", md)]), Vec::<String>::new());
    }

    #[test]
    fn html_anchors_count() {
        let md = "# T\n\n<a name=\"old-name\"></a>\n<div id='box'>x</div>\n\n[a](#old-name) [b](#box) [c](#t) [d](#missing)\n";
        assert_eq!(broken(&[("a.md", md)]), ["6: #missing (no heading or anchor #missing in a.md)"]);
    }

    #[test]
    fn link_forms_parse() {
        let md = "[a](<with space.md>) [b](x.md \"title\") [c](y_(1).md) [![img](i.png)](z.md)\n[multi\nline](w.md) \\[not](n.md) [d](q.md?plain=1#L3) [e](has%20space.md)\n";
        let targets: Vec<(usize, String)> = links(md).into_iter().map(|l| (l.line, l.target)).collect();
        let want = [(1, "with space.md"), (1, "x.md"), (1, "y_(1).md"), (1, "z.md"), (1, "i.png"), (3, "w.md"), (3, "q.md?plain=1#L3"), (3, "has%20space.md")];
        assert_eq!(targets, want.map(|(l, t)| (l, t.to_string())));
        let files = [
            ("a.md", md),
            ("with space.md", ""),
            ("x.md", ""),
            ("y_(1).md", ""),
            ("z.md", ""),
            ("i.png", ""),
            ("w.md", ""),
            ("q.md", ""),
            ("has space.md", ""),
        ];
        assert_eq!(broken(&files), Vec::<String>::new());
        assert!(links("[a](unclosed.md and more\n").is_empty());
        assert!(links("[a] (spaced.md)\n").is_empty());
    }
}
