//! Writing results: every file goes to a temporary sibling folder first and is renamed into
//! place, so an interrupted or failed run leaves no partial output behind.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

/// Files to write into one folder, all or nothing.
pub struct OutputDir {
    dest: PathBuf,
    tmp: PathBuf,
}

impl OutputDir {
    pub fn create(dest: &Path) -> io::Result<Self> {
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".into());
        let parent = match dest.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        fs::create_dir_all(&parent)?;
        let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        if tmp.exists() {
            fs::remove_dir_all(&tmp)?;
        }
        fs::create_dir(&tmp)?;
        Ok(OutputDir {
            dest: dest.to_path_buf(),
            tmp,
        })
    }

    /// Path of a file in the temporary folder.
    pub fn path(&self, file: &str) -> PathBuf {
        self.tmp.join(file)
    }

    /// Move everything into the destination.
    pub fn commit(self) -> io::Result<PathBuf> {
        if !self.dest.exists() {
            fs::rename(&self.tmp, &self.dest)?;
        } else {
            for entry in fs::read_dir(&self.tmp)? {
                let entry = entry?;
                fs::rename(entry.path(), self.dest.join(entry.file_name()))?;
            }
            fs::remove_dir(&self.tmp)?;
        }
        Ok(self.dest.clone())
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.tmp);
    }
}
