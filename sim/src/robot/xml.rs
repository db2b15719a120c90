//! A small XML reader, enough for URDF files: elements, attributes in single or double quotes, the five
//! predefined entities and numeric character references; comments, processing instructions, CDATA and
//! DOCTYPE are skipped, and text is dropped. A hand parser keeps the dependency set unchanged.

/// A syntax error of an XML document, with its line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("XML line {line}: {reason}")]
pub struct XmlError {
    /// 1-based line of the error.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

/// One XML element: its name, attributes in document order and child elements (text is dropped).
#[derive(Debug, Clone, PartialEq)]
pub struct XmlElement {
    /// Tag name.
    pub name: String,
    /// `(name, value)` pairs, entities decoded.
    pub attributes: Vec<(String, String)>,
    /// Child elements in document order.
    pub children: Vec<XmlElement>,
}

impl XmlElement {
    /// The value of attribute `key`, if present.
    #[must_use]
    pub fn attribute(&self, key: &str) -> Option<&str> {
        self.attributes.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// The first child element named `name`.
    #[must_use]
    pub fn child(&self, name: &str) -> Option<&XmlElement> {
        self.children.iter().find(|c| c.name == name)
    }
}

/// Parses an XML document into its root element (see the module docs for what is supported).
///
/// # Errors
/// [`XmlError`] naming the line of the first syntax error: an unterminated tag, comment or
/// attribute value, a mismatched end tag, an unknown entity, no root or more than one.
pub fn parse_xml(text: &str) -> Result<XmlElement, XmlError> {
    XmlReader { text, pos: 0 }.document()
}

/// Cursor over the document text; every index it stops at is an ASCII byte, so slicing is safe.
struct XmlReader<'a> {
    text: &'a str,
    pos: usize,
}

impl XmlReader<'_> {
    fn error(&self, what: &str) -> XmlError {
        let line = self.text.as_bytes()[..self.pos.min(self.text.len())].iter().filter(|&&b| b == b'\n').count() + 1;
        XmlError { line, reason: what.to_string() }
    }

    fn rest(&self) -> &str {
        &self.text[self.pos..]
    }

    /// Moves past the next occurrence of `end`, or fails with `what`.
    fn skip_past(&mut self, end: &str, what: &str) -> Result<(), XmlError> {
        match self.rest().find(end) {
            Some(i) => {
                self.pos += i + end.len();
                Ok(())
            }
            None => Err(self.error(what)),
        }
    }

    fn skip_whitespace(&mut self) {
        let skipped = self.rest().len() - self.rest().trim_start().len();
        self.pos += skipped;
    }

    fn name(&mut self) -> Result<String, XmlError> {
        let rest = self.rest();
        let end = rest
            .find(|c: char| c.is_whitespace() || matches!(c, '/' | '>' | '=' | '<' | '"' | '\''))
            .unwrap_or(rest.len());
        if end == 0 {
            return Err(self.error("expected a name"));
        }
        let name = rest[..end].to_string();
        self.pos += end;
        Ok(name)
    }

    fn document(mut self) -> Result<XmlElement, XmlError> {
        let mut stack: Vec<XmlElement> = Vec::new();
        let mut root: Option<XmlElement> = None;
        while let Some(i) = self.rest().find('<') {
            self.pos += i;
            let rest = self.rest();
            if rest.starts_with("<!--") {
                self.skip_past("-->", "unterminated comment")?;
            } else if rest.starts_with("<?") {
                self.skip_past("?>", "unterminated processing instruction")?;
            } else if rest.starts_with("<![CDATA[") {
                self.skip_past("]]>", "unterminated CDATA section")?;
            } else if rest.starts_with("<!") {
                self.skip_declaration()?;
            } else if rest.starts_with("</") {
                self.pos += 2;
                let name = self.name()?;
                self.skip_whitespace();
                if !self.rest().starts_with('>') {
                    return Err(self.error(&format!("end tag </{name}> is not closed by `>`")));
                }
                self.pos += 1;
                let Some(element) = stack.pop() else {
                    return Err(self.error(&format!("end tag </{name}> without a start tag")));
                };
                if element.name != name {
                    return Err(self.error(&format!("end tag </{name}> closes <{}>", element.name)));
                }
                self.attach(element, &mut stack, &mut root)?;
            } else {
                self.pos += 1;
                let (element, self_closing) = self.start_tag()?;
                if self_closing {
                    self.attach(element, &mut stack, &mut root)?;
                } else {
                    stack.push(element);
                }
            }
        }
        if let Some(open) = stack.last() {
            return Err(self.error(&format!("<{}> is never closed", open.name)));
        }
        root.ok_or_else(|| self.error("the document has no root element"))
    }

    /// Skips `<!DOCTYPE …>` and similar declarations, including a bracketed internal subset.
    fn skip_declaration(&mut self) -> Result<(), XmlError> {
        let mut depth = 0i32;
        for (i, c) in self.rest().char_indices() {
            match c {
                '[' => depth += 1,
                ']' => depth -= 1,
                '>' if depth <= 0 => {
                    self.pos += i + 1;
                    return Ok(());
                }
                _ => {}
            }
        }
        Err(self.error("unterminated declaration"))
    }

    /// Reads a start tag after its `<`: the element (no children yet) and whether it ended in `/>`.
    fn start_tag(&mut self) -> Result<(XmlElement, bool), XmlError> {
        let name = self.name()?;
        let mut attributes = Vec::new();
        loop {
            self.skip_whitespace();
            let rest = self.rest();
            if rest.starts_with("/>") {
                self.pos += 2;
                return Ok((XmlElement { name, attributes, children: Vec::new() }, true));
            }
            if rest.starts_with('>') {
                self.pos += 1;
                return Ok((XmlElement { name, attributes, children: Vec::new() }, false));
            }
            if rest.is_empty() {
                return Err(self.error(&format!("unterminated start tag <{name}>")));
            }
            let key = self.name()?;
            self.skip_whitespace();
            if !self.rest().starts_with('=') {
                return Err(self.error(&format!("attribute `{key}` of <{name}> has no `=`")));
            }
            self.pos += 1;
            self.skip_whitespace();
            let quote = match self.rest().chars().next() {
                Some(q @ ('"' | '\'')) => q,
                _ => return Err(self.error(&format!("attribute `{key}` of <{name}> is not quoted"))),
            };
            self.pos += 1;
            let Some(len) = self.rest().find(quote) else {
                return Err(self.error(&format!("unterminated value of attribute `{key}` of <{name}>")));
            };
            let raw = &self.rest()[..len];
            let value = decode_entities(raw).map_err(|e| self.error(&format!("attribute `{key}` of <{name}>: {e}")))?;
            self.pos += len + 1;
            attributes.push((key, value));
        }
    }

    /// Hands a finished element to its parent, or makes it the root.
    fn attach(
        &self,
        element: XmlElement,
        stack: &mut [XmlElement],
        root: &mut Option<XmlElement>,
    ) -> Result<(), XmlError> {
        match stack.last_mut() {
            Some(parent) => parent.children.push(element),
            None if root.is_none() => *root = Some(element),
            None => return Err(self.error(&format!("second root element <{}>", element.name))),
        }
        Ok(())
    }
}

/// Replaces the predefined entities and numeric character references of an attribute value.
fn decode_entities(raw: &str) -> Result<String, String> {
    if !raw.contains('&') {
        return Ok(raw.to_string());
    }
    let mut out = String::with_capacity(raw.len());
    let mut rest = raw;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let after = &rest[i + 1..];
        let Some(end) = after.find(';') else {
            return Err("`&` without a closing `;`".to_string());
        };
        let entity = &after[..end];
        let c = match entity {
            "lt" => '<',
            "gt" => '>',
            "amp" => '&',
            "quot" => '"',
            "apos" => '\'',
            _ => {
                let code = if let Some(hex) = entity.strip_prefix("#x").or_else(|| entity.strip_prefix("#X")) {
                    u32::from_str_radix(hex, 16).ok()
                } else if let Some(dec) = entity.strip_prefix('#') {
                    dec.parse().ok()
                } else {
                    None
                };
                code.and_then(char::from_u32).ok_or_else(|| format!("unknown entity `&{entity};`"))?
            }
        };
        out.push(c);
        rest = &after[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}
