// The /v1 API as the viewer uses it: the X-API-Key header, errors in words, jobs polled to the end.

const KEY_STORAGE = 'graspdb.apiKey';

/** An API answer that was not 2xx; `message` is the API's own words. */
export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

/** FastAPI's `detail` (a sentence, or a list of {loc, msg}) as one readable line per problem. */
export function describeDetail(detail) {
  if (typeof detail === 'string') return detail;
  if (Array.isArray(detail)) {
    return detail.map((e) => {
      const loc = (e.loc || []).filter((p, i) => !(i === 0 && (p === 'body' || p === 'query' || p === 'path')));
      return loc.length ? `${loc.join('.')}: ${e.msg}` : e.msg;
    }).join('\n');
  }
  return JSON.stringify(detail);
}

/** A job item's stored `{"error": {type, field, message}}` in words. */
export function describeItemError(error) {
  const where = error.field ? `${error.field}: ` : '';
  return `${where}${error.message}`;
}

export class Api {
  constructor() {
    this.key = sessionStorage.getItem(KEY_STORAGE) || '';
  }

  /** Ask for the key once (after a 401); remembered for this browser tab. */
  askKey() {
    const key = window.prompt('This graspdb service needs an API key (X-API-Key):', this.key);
    if (key === null) return false;
    this.key = key.trim();
    sessionStorage.setItem(KEY_STORAGE, this.key);
    return true;
  }

  /** fetch() with the key; a 401 asks for it and retries once; non-2xx throws ApiError. */
  async request(path, options = {}, retried = false) {
    const headers = { ...(options.headers || {}) };
    if (this.key) headers['X-API-Key'] = this.key;
    let response;
    try {
      response = await fetch(path, { ...options, headers });
    } catch (err) {
      throw new ApiError(0, `the service did not answer (${err.message})`);
    }
    if (response.status === 401 && !retried && this.askKey()) return this.request(path, options, true);
    if (!response.ok) {
      let message = `${response.status} ${response.statusText}`;
      try {
        message = describeDetail((await response.json()).detail);
      } catch { /* not JSON: keep the status line */ }
      throw new ApiError(response.status, message);
    }
    return response;
  }

  async json(path, options) {
    return (await this.request(path, options)).json();
  }

  post(path, body) {
    return this.json(path, { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  }

  upload(file) {
    const form = new FormData();
    form.append('file', file);
    return this.json('/v1/clouds', { method: 'POST', body: form });
  }

  /**
   * Queue `body` at an algorithm endpoint without waiting (?wait=0) and poll its job until done.
   * `onProgress(job)` sees every poll; `signal.cancelled` stops polling (the caller DELETEs the job).
   * Resolves to {jobId, answer}; an item error rejects with its message, as a 422 would.
   */
  async run(path, body, onProgress, signal = {}) {
    const accepted = await this.post(`${path}?wait=0`, body);
    const jobId = accepted.id;
    onProgress({ id: jobId, state: accepted.state, progress: { done: 0, total: 1 } });
    const job = await this.waitJob(jobId, onProgress, signal);
    const result = job.results[0];
    if (job.state === 'cancelled' || result === null) throw new ApiError(409, 'the job was cancelled');
    if (result.error) throw new ApiError(422, describeItemError(result.error));
    return { jobId, answer: result };
  }

  async waitJob(jobId, onProgress, signal = {}) {
    for (let delay = 150; ; delay = Math.min(delay * 1.5, 1000)) {
      const job = await this.json(`/v1/jobs/${jobId}`);
      onProgress(job);
      if (job.state === 'done' || job.state === 'cancelled' || signal.cancelled) return job;
      await new Promise((resolve) => setTimeout(resolve, delay));
    }
  }
}

// -- float32 arrays on the wire ------------------------------------------------------------------

/** base64 of little-endian float32 → Float32Array (the wire's points_b64). */
export function decodeFloat32(b64) {
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  return new Float32Array(bytes.buffer, 0, bytes.length / 4);
}

/** Float32Array → base64 (little-endian: every browser's typed arrays are). */
export function encodeFloat32(array) {
  const bytes = new Uint8Array(array.buffer, array.byteOffset, array.byteLength);
  let text = '';
  for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(text);
}
