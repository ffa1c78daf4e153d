// The page's diagnosis runs here, off the main thread, in its own wasm module (the crate
// `diagnosis-worker`), loaded only when the diagnosis panel runs. Messages in: a request as
// JSON; out: {progress} then {done}.
import init, { diagnose_json } from './pkg/diagnosis_worker.js';
const ready = init();
self.onmessage = async (e) => {
  await ready;
  const done = diagnose_json(e.data, (stage) => self.postMessage({ progress: stage }));
  self.postMessage({ done });
};
