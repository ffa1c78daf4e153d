// The page's diagnosis runs here, off the main thread: the same wasm module as the page,
// its `diagnose_json` export. Messages in: a request as JSON; out: {progress} then {done}.
import init, { diagnose_json } from './pkg/web.js';
const ready = init();
self.onmessage = async (e) => {
  await ready;
  const done = diagnose_json(e.data, (stage) => self.postMessage({ progress: stage }));
  self.postMessage({ done });
};
