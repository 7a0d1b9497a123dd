//! Finds where a key path sits in a JSON text, so errors found after parsing
//! (unequal zip lists, a field both set and swept, …) can still point at a
//! line and column.

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    Key(String),
    Index(usize),
}

/// A key path such as `zip[0].zeta`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyPath(pub Vec<Seg>);

impl KeyPath {
    pub fn key(mut self, k: &str) -> KeyPath {
        self.0.push(Seg::Key(k.to_string()));
        self
    }

    pub fn index(mut self, i: usize) -> KeyPath {
        self.0.push(Seg::Index(i));
        self
    }
}

impl KeyPath {
    /// A displayed key path read back against the JSON it points into:
    /// keys may hold dots (`sample.params.recoil.K_b`), so at each object
    /// the longest run of dot-separated pieces that is one of its keys is
    /// taken. What cannot be matched is kept as single keys.
    pub fn parse_in(shown: &str, json: &serde_json::Value) -> KeyPath {
        let mut pieces: Vec<Seg> = Vec::new();
        for part in shown.split('.') {
            let (key, rest) = part.split_once('[').map_or((part, ""), |(k, r)| (k, r));
            if !key.is_empty() {
                pieces.push(Seg::Key(key.to_string()));
            }
            for idx in rest.split('[').filter(|s| !s.is_empty()) {
                if let Ok(n) = idx.trim_end_matches(']').parse() {
                    pieces.push(Seg::Index(n));
                }
            }
        }
        let mut out = KeyPath::default();
        let mut at = Some(json);
        let mut i = 0;
        while i < pieces.len() {
            match (&pieces[i], at) {
                (Seg::Key(_), Some(serde_json::Value::Object(o))) => {
                    // The longest run of keys joined by dots that the object has.
                    let mut best = None;
                    let mut joined = String::new();
                    for (j, p) in pieces[i..].iter().enumerate() {
                        let Seg::Key(k) = p else { break };
                        if j > 0 {
                            joined.push('.');
                        }
                        joined.push_str(k);
                        if o.contains_key(&joined) {
                            best = Some((j, joined.clone()));
                        }
                    }
                    match best {
                        Some((j, k)) => {
                            at = o.get(&k);
                            out = out.key(&k);
                            i += j + 1;
                        }
                        None => {
                            if let Seg::Key(k) = &pieces[i] {
                                out = out.key(k);
                            }
                            at = None;
                            i += 1;
                        }
                    }
                }
                (Seg::Index(n), Some(serde_json::Value::Array(a))) => {
                    at = a.get(*n);
                    out = out.index(*n);
                    i += 1;
                }
                (seg, _) => {
                    out.0.push(seg.clone());
                    at = None;
                    i += 1;
                }
            }
        }
        out
    }
}

impl std::fmt::Display for KeyPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

struct Scanner<'a> {
    s: &'a [u8],
    pos: usize,
}

impl Scanner<'_> {
    fn ws(&mut self) {
        while self.pos < self.s.len() && self.s[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.pos).copied()
    }

    fn string(&mut self) -> Option<String> {
        if self.peek()? != b'"' {
            return None;
        }
        self.pos += 1;
        let start = self.pos;
        while self.pos < self.s.len() {
            match self.s[self.pos] {
                b'\\' => self.pos += 2,
                b'"' => {
                    let raw = std::str::from_utf8(&self.s[start..self.pos]).ok()?;
                    self.pos += 1;
                    return serde_json::from_str(&format!("\"{raw}\"")).ok();
                }
                _ => self.pos += 1,
            }
        }
        None
    }

    /// Skips one value; `None` on malformed input.
    fn skip(&mut self) -> Option<()> {
        self.ws();
        match self.peek()? {
            b'"' => self.string().map(|_| ()),
            b'{' => {
                self.pos += 1;
                loop {
                    self.ws();
                    if self.peek()? == b'}' {
                        self.pos += 1;
                        return Some(());
                    }
                    self.string()?;
                    self.ws();
                    if self.peek()? != b':' {
                        return None;
                    }
                    self.pos += 1;
                    self.skip()?;
                    self.ws();
                    if self.peek()? == b',' {
                        self.pos += 1;
                    }
                }
            }
            b'[' => {
                self.pos += 1;
                loop {
                    self.ws();
                    if self.peek()? == b']' {
                        self.pos += 1;
                        return Some(());
                    }
                    self.skip()?;
                    self.ws();
                    if self.peek()? == b',' {
                        self.pos += 1;
                    }
                }
            }
            _ => {
                while self.pos < self.s.len() && !b",]} \t\r\n".contains(&self.s[self.pos]) {
                    self.pos += 1;
                }
                Some(())
            }
        }
    }

    /// Moves to the value at `path` below the current value.
    fn descend(&mut self, path: &[Seg]) -> Option<()> {
        self.ws();
        let Some(first) = path.first() else {
            return Some(());
        };
        match (first, self.peek()?) {
            (Seg::Key(want), b'{') => {
                self.pos += 1;
                loop {
                    self.ws();
                    if self.peek()? == b'}' {
                        return None;
                    }
                    let key = self.string()?;
                    self.ws();
                    self.pos += 1; // ':'
                    if &key == want {
                        return self.descend(&path[1..]);
                    }
                    self.skip()?;
                    self.ws();
                    if self.peek()? == b',' {
                        self.pos += 1;
                    }
                }
            }
            (Seg::Index(want), b'[') => {
                self.pos += 1;
                for _ in 0..*want {
                    self.skip()?;
                    self.ws();
                    if self.peek()? != b',' {
                        return None;
                    }
                    self.pos += 1;
                }
                self.descend(&path[1..])
            }
            _ => None,
        }
    }
}

/// Line and column (1-based) of the value at `path` in `text`, or of the
/// deepest part of the path that exists.
pub fn locate(text: &str, path: &KeyPath) -> Option<(usize, usize)> {
    let mut best = None;
    for n in (0..=path.0.len()).rev() {
        let mut sc = Scanner { s: text.as_bytes(), pos: 0 };
        if sc.descend(&path.0[..n]).is_some() {
            sc.ws();
            best = Some(sc.pos);
            break;
        }
    }
    let pos = best?;
    let before = &text[..pos.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(pos, |nl| pos - nl - 1) + 1;
    Some((line, col))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_nested_keys_and_indices() {
        let text = "{\n  \"grid\": {\"e\": [1, 2]},\n  \"zip\": [\n    {\"k\": [1], \"zeta\": [1, 2]}\n  ]\n}";
        let p = KeyPath::default().key("zip").index(0).key("zeta");
        assert_eq!(p.to_string(), "zip[0].zeta");
        assert_eq!(locate(text, &p), Some((4, 24)));
        assert_eq!(locate(text, &KeyPath::default().key("grid").key("e")), Some((2, 17)));
        // A missing key points at its parent.
        assert_eq!(locate(text, &KeyPath::default().key("grid").key("d")), Some((2, 11)));
    }
}
