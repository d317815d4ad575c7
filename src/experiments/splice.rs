//! Replacing one section of an existing `RESULTS.md` (`cssm experiments --large`, `--limbs`),
//! leaving every other section as it was.

/// `doc` with the section that starts at `heading` replaced by `section` (from `heading` to
/// the next `## ` heading), or `section` inserted before "## Differences from the paper" (at
/// the end if that is missing too). The contents line gains `entry` (" · 9. Large clouds")
/// right after `after` ("8. Genus 1 and an open scan") if it lacks it.
pub fn splice_section(doc: &str, heading: &str, section: &str, entry: &str, after: &str) -> String {
    let mut out = match doc.find(heading) {
        Some(start) => {
            let rest = start + heading.len();
            let end = doc[rest..]
                .find("\n## ")
                .map_or(doc.len(), |i| rest + i + 1);
            format!("{}{}{}", &doc[..start], section, &doc[end..])
        }
        None => match doc.find("## Differences from the paper") {
            Some(at) => format!("{}{}{}", &doc[..at], section, &doc[at..]),
            None => format!("{doc}\n{section}"),
        },
    };
    if !out.contains(entry) {
        if let Some(at) = out.find(after) {
            out.insert_str(at + after.len(), entry);
        }
    }
    out
}
