//! The model set the page runs: the shipped one (fetched with the page, [`crate::load_shipped`]), the one the page's bridge serves
//! (`bridge --models DIR`), or one a lab drops in as files (the output of `catheter train set`).
//! Every set is checked the same way: its three weight files decode, and, when its manifest
//! comes with it, they hash to the manifest's `set_hash` (what a share link's `models=` names).

use std::rc::Rc;

use catheter_core::runner::Models;
use wasm_bindgen::JsCast;
use wasm_bindgen_futures::JsFuture;

/// The weight files a set is made of, in the order [`Models::decode`] takes them.
pub const SET_FILES: [&str; 3] = ["lstm.safetensors", "dqn.safetensors", "td3.safetensors"];
/// The stateful surrogate a set may carry beside them (the plant `surrogate-trial`).
pub const TRIAL_FILE: &str = "lstm_trial.safetensors";

/// Where the running set came from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// Shipped with the page (`models/` of the repository).
    Shipped,
    /// Served by the bridge that served the page.
    Served,
    /// Dropped in as files (their names).
    Files(Vec<String>),
}

/// A decoded set and what the page needs besides: the surrogate's file, for the diagnosis's
/// worker.
pub struct PageSet {
    /// The decoded models.
    pub models: Rc<Models>,
    /// Where they came from.
    pub source: Source,
    /// The surrogate's file (`lstm.safetensors`).
    pub surrogate_file: Rc<Vec<u8>>,
    /// The stateful surrogate's file, when the set has one: the shadow's model and the one
    /// the session's diagnosis runs (`catheter diagnose`'s default).
    pub trial_file: Option<Rc<Vec<u8>>>,
}

impl PageSet {
    /// The file of the surrogate the shadow runs: the stateful one where the set has it.
    pub fn shadow_file(&self) -> Rc<Vec<u8>> {
        self.trial_file.clone().unwrap_or_else(|| self.surrogate_file.clone())
    }
}

impl PageSet {
    /// The set's content hash (16 hex digits).
    pub fn hash(&self) -> String {
        self.models.set_hash.clone().unwrap_or_default()
    }

    /// One line for the page: which set runs.
    pub fn describe(&self) -> String {
        match &self.source {
            Source::Shipped => format!("the shipped set ({})", self.hash()),
            Source::Served => format!("set {} served by the bridge", self.hash()),
            Source::Files(names) => format!("set {} from your files ({})", self.hash(), names.join(", ")),
        }
    }
}

/// A set as a component property, compared by identity (a set never changes once loaded).
#[derive(Clone)]
pub struct SetRef(pub Rc<PageSet>);

impl PartialEq for SetRef {
    fn eq(&self, o: &Self) -> bool {
        Rc::ptr_eq(&self.0, &o.0)
    }
}

/// The shipped set as a [`PageSet`].
pub fn shipped() -> Result<PageSet, String> {
    let (models, surrogate_file, trial) = crate::shipped()?;
    Ok(PageSet { models, source: Source::Shipped, surrogate_file, trial_file: Some(trial) })
}

/// Decode a set from its files, given as (file name, bytes): the three of [`SET_FILES`], and
/// optionally `manifest.json` (checked against) and [`TRIAL_FILE`]. Other files are named in
/// the error, so that a wrong folder is seen at once.
pub fn decode(files: &[(String, Vec<u8>)], source: Source) -> Result<PageSet, String> {
    let find = |name: &str| files.iter().find(|(n, _)| n == name).map(|(_, b)| b.as_slice());
    let known = |n: &str| SET_FILES.contains(&n) || n == TRIAL_FILE || n == "manifest.json";
    if let Some((stray, _)) = files.iter().find(|(n, _)| !known(n)) {
        return Err(format!("{stray} is not a file of a model set (expected {}, optionally manifest.json and {TRIAL_FILE})", SET_FILES.join(", ")));
    }
    let missing: Vec<&str> = SET_FILES.iter().copied().filter(|f| find(f).is_none()).collect();
    if !missing.is_empty() {
        return Err(format!("the model set has no {}", missing.join(", ")));
    }
    let [lstm, dqn, td3] = SET_FILES.map(|f| find(f).unwrap_or_default());
    let mut m = Models::decode(lstm, dqn, td3).map_err(|e| e.to_string())?;
    if let Some(trial) = find(TRIAL_FILE) {
        m = m.with_trial(trial).map_err(|e| e.to_string())?;
    }
    if let Some(manifest) = find("manifest.json") {
        use catheter_wire::model_set::{Manifest, SetHash};
        // The hash `Models::decode` took of the files, not a second pass over them.
        let files = m.set_hash.clone().and_then(|h| SetHash::try_from(h).ok()).ok_or("the weight files gave no set hash")?;
        Manifest::parse(manifest).and_then(|v| v.vouch(files)).map_err(|e| e.to_string())?;
    }
    let trial_file = find(TRIAL_FILE).map(|b| Rc::new(b.to_vec()));
    Ok(PageSet { models: Rc::new(m), source, surrogate_file: Rc::new(lstm.to_vec()), trial_file })
}

/// GET `url` relative to the page; `None` when the server has no such file (HTTP 404).
///
/// Through `fetch` itself: gloo-net's client would add 20 kB to the page's wasm for one GET.
pub async fn fetch_bytes(url: &str) -> Result<Option<Vec<u8>>, String> {
    let w = web_sys::window().ok_or("no window")?;
    let r: web_sys::Response = JsFuture::from(w.fetch_with_str(url)).await.map_err(|_| format!("{url}: no answer"))?.unchecked_into();
    if r.status() == 404 {
        return Ok(None);
    }
    if !r.ok() {
        return Err(format!("{url}: HTTP {}", r.status()));
    }
    let b = JsFuture::from(r.array_buffer().map_err(|_| format!("{url}: no body"))?).await.map_err(|_| format!("{url}: could not be read"))?;
    Ok(Some(js_sys::Uint8Array::new(&b).to_vec()))
}

/// The model set the server of the page offers at `models/` (`bridge --models DIR`), decoded
/// and checked against its manifest; `None` when it offers none.
pub async fn served() -> Result<Option<PageSet>, String> {
    let Some(manifest) = fetch_bytes("models/manifest.json").await? else { return Ok(None) };
    let mut files = vec![("manifest.json".to_string(), manifest)];
    for f in SET_FILES {
        files.push((f.to_string(), fetch_bytes(&format!("models/{f}")).await?.ok_or(format!("models/{f} is missing"))?));
    }
    decode(&files, Source::Served).map(Some)
}

/// The chosen files of an `<input type=file multiple>`: (name, bytes).
pub async fn read_files(files: Option<web_sys::FileList>) -> Result<Vec<(String, Vec<u8>)>, String> {
    let Some(files) = files else { return Ok(Vec::new()) };
    let mut out = Vec::new();
    for k in 0..files.length() {
        let Some(f) = files.get(k) else { continue };
        let name = f.name();
        let b = JsFuture::from(f.array_buffer()).await.map_err(|_| format!("{name}: could not be read"))?;
        out.push((name, js_sys::Uint8Array::new(&b).to_vec()));
    }
    Ok(out)
}
