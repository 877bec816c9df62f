//! A spec's worlds: the `worlds` list, or the profile's world without one, and the
//! routes every world must have.

use std::ops::Range;
use std::path::Path;

use toml::Spanned;

use sim::world::World;

use super::{sha256_hex, stem_label, Source, SpecWorld};
use crate::error::{Error, Result};

/// `worlds`: "warehouse" (the embedded one) or world files; no two with one label.
pub(super) fn worlds(list: &Spanned<Vec<Spanned<String>>>, src: &Source) -> Result<Vec<SpecWorld>> {
    let mut worlds: Vec<SpecWorld> = Vec::new();
    for entry in src.checked(list, "worlds", |s: &String| s.clone())? {
        let world = world(entry, src)?;
        if let Some(other) = worlds.iter().find(|w| w.label == world.label) {
            return Err(src.error_at(
                entry.span(),
                format!(
                    "worlds: '{}' and '{}' would both be called '{}' in run ids",
                    other.file.as_deref().unwrap_or("warehouse"),
                    entry.get_ref(),
                    world.label
                ),
            ));
        }
        worlds.push(world);
    }
    Ok(worlds)
}

/// One `worlds` entry, loaded.
fn world(entry: &Spanned<String>, src: &Source) -> Result<SpecWorld> {
    let at = |message: String| src.error_at(entry.span(), message);
    if entry.get_ref() == "warehouse" {
        let (world, text) = World::load(None).map_err(|e| at(e.to_string()))?;
        return Ok(SpecWorld {
            label: "warehouse".into(),
            file: None,
            sha256: sha256_hex(text.as_bytes()),
            world,
            text,
        });
    }
    world_file(&src.beside(entry.get_ref()), entry.get_ref().clone(), at)
}

/// A world file, loaded, with `entry` its path as the manifest records it; `at`
/// places an error in the spec.
fn world_file(file: &Path, entry: String, at: impl Fn(String) -> Error) -> Result<SpecWorld> {
    let (world, text) = World::load(Some(file)).map_err(|e| match e {
        sim::Error::Io { source, .. } => at(format!(
            "cannot read world file {}: {source}",
            file.display()
        )),
        e => at(e.to_string()),
    })?;
    Ok(SpecWorld {
        label: stem_label(file),
        file: Some(entry),
        sha256: sha256_hex(text.as_bytes()),
        world,
        text,
    })
}

/// The world of a spec without `worlds`: the profile's, recorded by its path from the
/// spec's folder; an error names the profile's line in the spec.
pub(super) fn profile_world(
    profile: &crate::dataset::profile::SpecProfile,
    span: Range<usize>,
    src: &Source,
) -> Result<SpecWorld> {
    let at = |message: String| src.error_at(span.clone(), message);
    let Some(file) = &profile.profile.world else {
        return Err(at(format!(
            "worlds: missing, and profile {} names no world; list the worlds",
            profile.entry
        )));
    };
    let spec_dir = src.path.parent().unwrap_or(Path::new(""));
    let entry = file.strip_prefix(spec_dir).unwrap_or(file);
    world_file(file, entry.to_string_lossy().into_owned(), at)
}

/// `routes`, each in every world; without it, every world's default route must exist
/// (an error then points at `worlds`).
pub(super) fn routes(
    list: Option<&Spanned<Vec<Spanned<String>>>>,
    worlds_span: Range<usize>,
    worlds: &[SpecWorld],
    src: &Source,
) -> Result<Option<Vec<String>>> {
    let Some(list) = list else {
        for w in worlds {
            w.world
                .default_route()
                .map_err(|e| src.error_at(worlds_span.clone(), format!("{}: {e}", w.label)))?;
        }
        return Ok(None);
    };
    let routes = src.checked(list, "routes", |s: &String| s.clone())?;
    for route in routes {
        for w in worlds {
            w.world
                .route(route.get_ref())
                .map_err(|e| src.error_at(route.span(), format!("world '{}': {e}", w.label)))?;
        }
    }
    Ok(Some(routes.iter().map(|r| r.get_ref().clone()).collect()))
}
