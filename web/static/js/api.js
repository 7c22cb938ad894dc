// Calls to the dashboard's JSON API (/api, see docs/api.md): every POST carries the session's CSRF token.
const csrf = () => document.querySelector('meta[name="csrf-token"]').content;

export class ApiError extends Error {
  constructor(message, status, data) { super(message); this.status = status; this.data = data; }
}

async function answer(response) {
  let data = null;
  const type = response.headers.get("Content-Type") || "";
  if (type.includes("application/json")) data = await response.json();
  if (response.status === 401) {
    location.href = "/login?expired=1&next=" + encodeURIComponent(location.pathname + location.hash);
  }
  if (!response.ok) {
    throw new ApiError((data && (data.error || data.message)) || `${response.status} ${response.statusText}`, response.status, data);
  }
  return data;
}

async function send(path, init) {
  let response;
  try {
    response = await fetch(path, { credentials: "same-origin", ...init });
  } catch (err) {
    throw new ApiError("no connection to the machine's computer", 0, null);
  }
  return answer(response);
}

export function get(path, params) {
  const query = params ? "?" + new URLSearchParams(Object.entries(params).filter(([, v]) => v !== null && v !== undefined)) : "";
  return send(path + query, { method: "GET", headers: { Accept: "application/json" } });
}

export function post(path, body, { keepalive = false } = {}) {
  return send(path, {
    method: "POST", keepalive,
    headers: { "Content-Type": "application/json", Accept: "application/json", "X-CSRF-Token": csrf() },
    body: JSON.stringify(body || {}),
  });
}

export function upload(path, formData) {
  return send(path, { method: "POST", headers: { Accept: "application/json", "X-CSRF-Token": csrf() }, body: formData });
}

export const role = () => document.querySelector('meta[name="role"]').content;
