//! Reading and writing meshes, ground truth and maps. Every error names the file and,
//! where it can, the line or byte offset, and says what was expected.

pub mod error;
pub mod groundtruth;
pub mod npy;
pub mod obj;
pub mod off;
pub mod ply;
mod text;

pub use error::{IoError, Location, ParseError};
pub use groundtruth::IndexBase;

use cycomatch_stages::Mesh;
use std::path::Path;

/// Mesh file formats, chosen by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    Off,
    Obj,
    Ply,
}

impl MeshFormat {
    pub fn from_path(path: &Path) -> Result<Self, IoError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or_default()
            .to_ascii_lowercase();
        match ext.as_str() {
            "off" => Ok(MeshFormat::Off),
            "obj" => Ok(MeshFormat::Obj),
            "ply" => Ok(MeshFormat::Ply),
            _ => Err(IoError::UnknownFormat {
                path: path.to_path_buf(),
                extension: ext,
            }),
        }
    }
}

/// True for the file names `read_mesh` can load.
pub fn is_mesh_file(path: &Path) -> bool {
    MeshFormat::from_path(path).is_ok()
}

/// Parses mesh bytes in the given format and validates the result.
pub fn parse_mesh(bytes: &[u8], format: MeshFormat, path: &Path) -> Result<Mesh, IoError> {
    let raw = match format {
        MeshFormat::Off => off::parse(bytes),
        MeshFormat::Obj => obj::parse(bytes),
        MeshFormat::Ply => ply::parse(bytes),
    }
    .map_err(|e| e.in_file(path))?;
    Mesh::new(raw.vertices, raw.faces).map_err(|source| IoError::Mesh {
        path: path.to_path_buf(),
        source,
    })
}

/// Loads a mesh (OFF, OBJ or PLY, by extension).
pub fn read_mesh(path: impl AsRef<Path>) -> Result<Mesh, IoError> {
    let path = path.as_ref();
    let format = MeshFormat::from_path(path)?;
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    parse_mesh(&bytes, format, path)
}

/// Writes a mesh in the format its extension names (PLY is binary little-endian).
pub fn write_mesh(path: impl AsRef<Path>, mesh: &Mesh) -> Result<(), IoError> {
    let path = path.as_ref();
    let bytes = match MeshFormat::from_path(path)? {
        MeshFormat::Off => off::write(mesh).into_bytes(),
        MeshFormat::Obj => obj::write(mesh).into_bytes(),
        MeshFormat::Ply => ply::write(mesh, None),
    };
    write_atomically(path, &bytes)
}

/// Writes a PLY with per-vertex colours.
pub fn write_coloured_ply(
    path: impl AsRef<Path>,
    mesh: &Mesh,
    colours: &[[u8; 3]],
) -> Result<(), IoError> {
    write_atomically(path.as_ref(), &ply::write(mesh, Some(colours)))
}

/// Reads a `.vts` file (1-based) as 0-based indices, checked against `n_vertices` when given.
pub fn read_vts(path: impl AsRef<Path>, n_vertices: Option<usize>) -> Result<Vec<u32>, IoError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    groundtruth::parse_vts(&bytes, n_vertices).map_err(|e| e.in_file(path))
}

/// Reads a point map file with the given index base.
pub fn read_map(
    path: impl AsRef<Path>,
    base: IndexBase,
    n_source: Option<usize>,
    n_target: Option<usize>,
) -> Result<Vec<u32>, IoError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| IoError::io(path, e))?;
    groundtruth::parse_map(&bytes, base, n_source, n_target).map_err(|e| e.in_file(path))
}

/// Writes a point map (0-based, direction in the header).
pub fn write_map(
    path: impl AsRef<Path>,
    map: &[u32],
    source: &str,
    target: &str,
) -> Result<(), IoError> {
    write_atomically(
        path.as_ref(),
        groundtruth::write_map(map, source, target).as_bytes(),
    )
}

/// Writes through a temporary file and a rename, so a killed process never leaves half a file.
///
/// A file that already holds exactly these bytes is left alone (reruns rewrite nothing). No
/// fsync: these are derived outputs, reproducible from the cache, and the rename is atomic
/// against a killed process; the cache's own blobs are the ones made durable.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    remove_stale_temporaries(dir);
    if std::fs::metadata(path).is_ok_and(|m| m.len() == bytes.len() as u64)
        && std::fs::read(path).is_ok_and(|old| old == bytes)
    {
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(|e| IoError::io(dir, e))?;
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    let tmp = dir.join(format!(".{name}.tmp.{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        IoError::io(path, e)
    })
}

/// Removes, once per folder and process, the temporary files killed writers left there
/// (`.{name}.tmp.{pid}` of a process that no longer exists), so that a rerun after kill -9
/// leaves a clean folder. Only where `/proc` tells which processes live (Linux); the file of a
/// live writer on this machine is never touched (one on another machine sharing the folder is
/// not seen: two machines writing one output folder at once race anyway, the last rename
/// wins), and failures are ignored (the files are hidden and harmless).
fn remove_stale_temporaries(dir: &Path) {
    use std::collections::HashSet;
    use std::sync::Mutex;
    static CLEANED: Mutex<Option<HashSet<std::path::PathBuf>>> = Mutex::new(None);
    let proc_dir = Path::new("/proc");
    if !proc_dir.join("self").exists() {
        return;
    }
    {
        let mut cleaned = CLEANED.lock().unwrap_or_else(|e| e.into_inner());
        if !cleaned
            .get_or_insert_with(HashSet::new)
            .insert(dir.to_path_buf())
        {
            return;
        }
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let file_name = entry.file_name();
        let Some(pid) = file_name
            .to_str()
            .filter(|n| n.starts_with('.'))
            .and_then(|n| n.rsplit_once(".tmp."))
            .and_then(|(_, p)| p.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != std::process::id() && !proc_dir.join(pid.to_string()).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}
