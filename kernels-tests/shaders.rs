//! Every shader family parses and validates with naga, without an adapter, and every file
//! in `shaders/` is registered (so none is left untested), as are the families `build.rs`
//! generates.

use hopgpu::gpu::validate_wgsl;
use hopgpu::kernels::{GENERATED, SHADERS};

#[test]
fn every_shader_validates_with_naga() {
    for (family, source) in SHADERS {
        if let Err(e) = validate_wgsl(family, source, family.ends_with("_subgroup")) {
            panic!("{e}");
        }
    }
}

#[test]
fn every_shader_file_is_registered() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .expect("shaders/ exists")
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".wgsl"))
                .map(String::from)
        })
        .collect();
    // A generated family with a file in shaders/ would be a stale copy nothing includes.
    for g in GENERATED {
        assert!(
            !files.iter().any(|f| f == g),
            "shaders/{g}.wgsl exists, but build.rs generates {g}"
        );
    }
    files.extend(GENERATED.iter().map(|g| g.to_string()));
    files.sort();
    let mut registered: Vec<String> = SHADERS.iter().map(|(f, _)| f.to_string()).collect();
    registered.sort();
    assert_eq!(
        files, registered,
        "shaders/*.wgsl plus kernels::GENERATED and kernels::SHADERS differ"
    );
}

#[test]
fn subgroup_families_need_the_capability() {
    for (family, source) in SHADERS.iter().filter(|(f, _)| f.ends_with("_subgroup")) {
        assert!(
            validate_wgsl(family, source, false).is_err(),
            "{family} validated without subgroups"
        );
    }
}

#[test]
fn invalid_wgsl_is_an_error_naming_the_family() {
    let e = validate_wgsl("broken", "fn main( {", false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("broken"), "{e}");
}
