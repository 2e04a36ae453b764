// HTTP: the API's calls (with the optional token), errors shown on the page, throttling.

import { $, hook, S } from "./state.js";

export class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field || null;
  }
}

// A server started with --token asks for it on every API call: it comes from the page's address
// (`/#token=...`) or a prompt after the first 401, and is kept for this tab only.
export const TOKEN_KEY = "swarmstep-token";
{
  const m = /[#&]token=([^&]+)/.exec(location.hash);
  if (m) {
    sessionStorage.setItem(TOKEN_KEY, decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

// EventSource cannot send a header: the stream takes the token as `access_token`.
export function withToken(path) {
  const t = token();
  if (!t) return path;
  return path + (path.includes("?") ? "&" : "?") + "access_token=" + encodeURIComponent(t);
}

// Paths are relative to the page, so it also works behind a proxy that mounts it under a prefix.
export async function api(method, path, body, retried) {
  const opts = { method, headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  if (token()) opts.headers["Authorization"] = "Bearer " + token();
  const res = await fetch(path, opts);
  if (res.status === 401 && !retried) {
    const t = window.prompt("This swarmstep server needs its access token:");
    if (t) {
      sessionStorage.setItem(TOKEN_KEY, t.trim());
      return api(method, path, body, true);
    }
  }
  const text = await res.text();
  if (!res.ok) {
    hook.failed.push({ method, path, status: res.status });
    if (hook.failed.length > 200) hook.failed.splice(0, 100);
    let code = "http_" + res.status;
    let message = text || res.statusText;
    let field = null;
    try {
      const e = JSON.parse(text).error;
      code = e.code;
      message = e.message;
      field = e.field || null;
    } catch (_) {
      /* not the API's error shape */
    }
    throw new ApiError(res.status, code, message, field);
  }
  if (!text) return null;
  const type = res.headers.get("content-type") || "";
  return type.includes("json") ? JSON.parse(text) : text;
}

let errorTimer = null;

export function showError(e) {
  const msg = e instanceof Error ? e.message : String(e);
  hook.errors.push(msg);
  $("error").textContent = msg;
  clearTimeout(errorTimer);
  errorTimer = setTimeout(() => ($("error").textContent = ""), 10000);
}

// Run an action from a button; report its error on the page.
export async function act(fn) {
  try {
    $("error").textContent = "";
    return await fn();
  } catch (e) {
    showError(e);
    return undefined;
  }
}

// At most one call of `fn` in flight, and at most one per `ms`; calls in between coalesce.
export function throttled(fn, ms) {
  let busy = false;
  let again = false;
  let last = 0;
  const run = async () => {
    if (busy) {
      again = true;
      return;
    }
    busy = true;
    const wait = last + ms - Date.now();
    if (wait > 0) await new Promise((r) => setTimeout(r, wait));
    last = Date.now();
    try {
      await fn();
    } catch (e) {
      if (!(e instanceof ApiError && e.status === 404)) console.warn(e);
    }
    busy = false;
    if (again) {
      again = false;
      run();
    }
  };
  return run;
}

export const sessionPath = (p = "") => `v1/sessions/${encodeURIComponent(S.sel)}${p}`;
