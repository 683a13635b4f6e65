//! A user's own MJCF, read as text: its `<include>`s expanded into one text
//! (`expand_includes`), so a job can carry it to a worker on another machine, and the files
//! its assets read (`asset_files`: meshes, textures), which go beside it and are handed to
//! MuJoCo by name, read from disk beside the scene file or from the texts sent with a spec
//! (`SceneFiles`).

/// How deep `<include>`s may nest (a file that includes itself stops here, named).
const INCLUDE_DEPTH: usize = 8;

/// A user's MJCF with every `<include file="…"/>` replaced by the included file's elements
/// (what MuJoCo does when it loads the file), so the model is one self-contained text that a
/// job carries and a worker on another machine loads from a string. `read` gives a file's text
/// by the name the include uses.
pub fn expand_includes(
    xml: &str,
    read: &mut dyn FnMut(&str) -> Result<String, String>,
) -> Result<String, String> {
    expand(xml, read, 0)
}

fn expand(
    xml: &str,
    read: &mut dyn FnMut(&str) -> Result<String, String>,
    depth: usize,
) -> Result<String, String> {
    let mut out = String::with_capacity(xml.len());
    let mut rest = xml;
    while let Some(at) = rest.find('<') {
        out.push_str(&rest[..at]);
        rest = &rest[at..];
        if rest.starts_with("<!--") {
            // A comment is kept as it is, includes and all.
            let end = rest.find("-->").map_or(rest.len(), |e| e + 3);
            out.push_str(&rest[..end]);
            rest = &rest[end..];
            continue;
        }
        let is_include = rest.starts_with("<include")
            && rest[8..].starts_with(|c: char| c.is_whitespace() || c == '/' || c == '>');
        let end = rest.find('>').map_or(rest.len(), |e| e + 1);
        if !is_include {
            out.push_str(&rest[..end]);
            rest = &rest[end..];
            continue;
        }
        let tag = &rest[..end];
        let name = attribute(tag, "file").ok_or_else(|| format!("`{tag}` names no file"))?;
        if depth >= INCLUDE_DEPTH {
            return Err(format!(
                "include `{name}`: includes nest deeper than {INCLUDE_DEPTH} (a file that includes itself?)"
            ));
        }
        let text = read(&name).map_err(|e| format!("include `{name}`: {e}"))?;
        let inner = children_of_root(&text)
            .ok_or_else(|| format!("include `{name}`: not an MJCF file (no <mujoco> element)"))?;
        out.push_str(&expand(inner, read, depth + 1)?);
        rest = &rest[end..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The value of `name="…"` (or `'…'`) in a start tag.
fn attribute(tag: &str, name: &str) -> Option<String> {
    let mut search = tag;
    while let Some(at) = search.find(name) {
        let before = search[..at].chars().last();
        let after = search[at + name.len()..].trim_start();
        if before.is_some_and(char::is_whitespace) {
            if let Some(value) = after.strip_prefix('=') {
                let value = value.trim_start();
                let quote = value.chars().next()?;
                if quote == '"' || quote == '\'' {
                    let value = &value[1..];
                    return value.find(quote).map(|e| value[..e].to_string());
                }
            }
        }
        search = &search[at + name.len()..];
    }
    None
}

/// What is inside an included file's `<mujoco>` element.
fn children_of_root(text: &str) -> Option<&str> {
    let start = text.find("<mujoco")?;
    let open_end = start + text[start..].find('>')?;
    if text[..open_end].ends_with('/') {
        return Some("");
    }
    let close = text.rfind("</mujoco>")?;
    (close > open_end).then(|| &text[open_end + 1..close])
}

/// The files a user's MJCF reads for its assets (meshes, skins, height fields, textures), by
/// the path the compiler opens: each `file` (and a cube texture's six `file…` faces) under the
/// `<compiler>`'s `meshdir` (meshes, skins, height fields) or `texturedir` (textures), either
/// defaulting to its `assetdir`. A model loaded from a string finds them only among the assets
/// handed to MuJoCo with it, so a job carries them (through the artifact store).
pub fn asset_files(xml: &str) -> Vec<String> {
    let tags = start_tags(xml);
    let compiler = |name: &str| {
        tags.iter()
            .filter(|(element, _)| *element == "compiler")
            .find_map(|(_, tag)| attribute(tag, name))
    };
    let asset_dir = compiler("assetdir");
    let mesh_dir = compiler("meshdir").or(asset_dir.clone());
    let texture_dir = compiler("texturedir").or(asset_dir);
    let mut files = Vec::new();
    for (element, tag) in &tags {
        let (dir, attributes): (&Option<String>, &[&str]) = match *element {
            "mesh" | "skin" | "hfield" => (&mesh_dir, &["file"]),
            "texture" => (
                &texture_dir,
                &[
                    "file",
                    "fileright",
                    "fileleft",
                    "fileup",
                    "filedown",
                    "filefront",
                    "fileback",
                ],
            ),
            _ => continue,
        };
        for a in attributes {
            if let Some(name) = attribute(tag, a) {
                let path = match dir {
                    Some(d) if !d.is_empty() && !name.starts_with('/') => {
                        format!("{}/{name}", d.trim_end_matches('/'))
                    }
                    _ => name,
                };
                if !files.contains(&path) {
                    files.push(path);
                }
            }
        }
    }
    files
}

/// Every start tag outside comments, with its element's name.
fn start_tags(xml: &str) -> Vec<(&str, &str)> {
    let mut tags = Vec::new();
    let mut rest = xml;
    while let Some(at) = rest.find('<') {
        rest = &rest[at..];
        if rest.starts_with("<!--") {
            rest = rest.find("-->").map_or("", |e| &rest[e + 3..]);
            continue;
        }
        let end = rest.find('>').map_or(rest.len(), |e| e + 1);
        let tag = &rest[..end];
        let name_end = tag[1..]
            .find(|c: char| c.is_whitespace() || c == '/' || c == '>')
            .map_or(tag.len(), |e| e + 1);
        tags.push((&tag[1..name_end], tag));
        rest = &rest[end..];
    }
    tags
}

/// Where a scene's `mjcf` file is read from.
#[derive(Clone, Copy, Debug)]
pub enum SceneFiles<'a> {
    /// From disk, relative to the scene file.
    Disk,
    /// Only from the texts sent with the spec, by name: no path on this machine is opened
    /// (a spec that came over HTTP).
    Sent(&'a std::collections::BTreeMap<String, String>),
}

/// The asset files of `xml` as they are at hand: read from `folder` on disk, or those among
/// the files sent (a job's others come from the store: `SceneSpec::missing_assets`).
pub(super) fn read_assets(
    xml: &str,
    files: SceneFiles,
    folder: &std::path::Path,
) -> Result<std::collections::BTreeMap<String, Vec<u8>>, String> {
    let mut assets = std::collections::BTreeMap::new();
    for name in asset_files(xml) {
        let bytes = match files {
            SceneFiles::Disk => std::fs::read(folder.join(&name)).map_err(|e| {
                format!(
                    "cannot read the asset file {}: {e}",
                    folder.join(&name).display()
                )
            })?,
            SceneFiles::Sent(sent) => match sent.get(&name) {
                Some(text) => text.clone().into_bytes(),
                None => continue,
            },
        };
        assets.insert(name, bytes);
    }
    Ok(assets)
}

/// The scene's own MJCF at `path` (beside the scene `file`, or among the files sent): where it
/// was read from, and its text with its includes expanded.
pub fn read_expanded(
    path: &str,
    file: &str,
    files: SceneFiles,
) -> Result<(std::path::PathBuf, String), String> {
    let (full, xml) = match files {
        SceneFiles::Disk => {
            let full = std::path::Path::new(file)
                .parent()
                .unwrap_or(std::path::Path::new("."))
                .join(path);
            match std::fs::read_to_string(&full) {
                Ok(xml) => (full, xml),
                Err(e) => return Err(format!("mjcf `{}`: cannot read it: {e}", full.display())),
            }
        }
        SceneFiles::Sent(sent) => match sent.get(path) {
            Some(xml) => (std::path::PathBuf::from(path), xml.clone()),
            None => {
                return Err(format!(
                    "mjcf `{path}`: not among the files sent with the spec ({}); a spec \
                     sent to the service names no file on the server",
                    names_of(sent)
                ))
            }
        },
    };
    // Its includes become part of the text, from beside it (or from the files sent).
    let folder = full
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_default();
    let mut read = |name: &str| -> Result<String, String> {
        match files {
            SceneFiles::Disk => std::fs::read_to_string(folder.join(name))
                .map_err(|e| format!("cannot read {}: {e}", folder.join(name).display())),
            SceneFiles::Sent(sent) => sent.get(name).cloned().ok_or_else(|| {
                format!(
                    "not among the files sent with the spec ({})",
                    names_of(sent)
                )
            }),
        }
    };
    match expand_includes(&xml, &mut read) {
        Ok(xml) => Ok((full, xml)),
        Err(e) => Err(format!("mjcf `{}`: {e}", full.display())),
    }
}

/// The names of the files sent with a spec, for an error.
pub fn names_of(sent: &std::collections::BTreeMap<String, String>) -> String {
    if sent.is_empty() {
        "none were sent".into()
    } else {
        sent.keys()
            .map(|k| format!("`{k}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::asset_files;

    #[test]
    fn an_mjcf_s_asset_files_are_named_as_the_compiler_opens_them() {
        let xml = r#"<mujoco><compiler meshdir="meshes/" assetdir="assets"/>
            <!-- <mesh file="commented.stl"/> -->
            <asset><mesh name="a" file="a.stl"/><mesh name="b" file="/abs/b.obj"/>
            <mesh name="again" file="a.stl"/>
            <texture name="t" type="2d" file="wood.png"/>
            <texture name="c" type="cube" fileright="r.png" fileleft="l.png"/>
            <texture name="builtin" type="2d" builtin="checker"/>
            <hfield name="h" file="ground.png"/><material name="m" texture="t"/></asset>
            <worldbody><geom type="mesh" mesh="a"/></worldbody></mujoco>"#;
        assert_eq!(
            asset_files(xml),
            [
                "meshes/a.stl",
                "/abs/b.obj",
                "assets/wood.png",
                "assets/r.png",
                "assets/l.png",
                "meshes/ground.png"
            ]
        );
        assert!(asset_files("<mujoco><worldbody/></mujoco>").is_empty());
    }
}
