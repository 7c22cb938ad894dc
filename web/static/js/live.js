// The live snapshot: a full one when the stream opens, then deltas (Server-Sent Events, /api/events).
// When the stream breaks, or goes quiet longer than the server's keep-alive allows, the page says it is
// offline and reconnects by itself with a growing pause; a login that ran out goes back to the login page.
import { get } from "./api.js";

const QUIET_LIMIT_MS = 6000; // the server pings every 2 s when nothing changes
const listeners = new Set();
let snapshot = null;
let source = null;
let online = false;
let attempts = 0;
let lastEventMs = 0;
let retryTimer = null;
const connectionListeners = new Set();

export const current = () => snapshot;
export const isOnline = () => online;
export function subscribe(fn) { listeners.add(fn); if (snapshot) fn(snapshot, Object.keys(snapshot)); }
export function onConnection(fn) { connectionListeners.add(fn); fn(online, attempts); }

function publish(changedKeys) {
  window.__liveVersion = snapshot.version; // for tests and bench/bench_web.py
  window.__liveUpdates = (window.__liveUpdates || 0) + 1;
  for (const fn of listeners) {
    try { fn(snapshot, changedKeys); } catch (err) { console.error(err); }
  }
}

function setOnline(value, reason = "") {
  if (online === value && value) return;
  online = value;
  for (const fn of connectionListeners) fn(online, attempts, reason);
}

function handle(kind, event) {
  lastEventMs = Date.now();
  if (kind === "ping") { setOnline(true); return; }
  const data = JSON.parse(event.data);
  if (kind === "snapshot") snapshot = data;
  else snapshot = { ...(snapshot || {}), ...data };
  attempts = 0;
  setOnline(true);
  publish(Object.keys(data));
}

function connect() {
  clearTimeout(retryTimer);
  if (source) source.close();
  source = new EventSource("/api/events");
  lastEventMs = Date.now();
  source.addEventListener("snapshot", (e) => handle("snapshot", e));
  source.addEventListener("delta", (e) => handle("delta", e));
  source.addEventListener("ping", (e) => handle("ping", e));
  source.addEventListener("expired", () => { location.href = "/login?expired=1"; });
  source.onerror = () => lost("the stream from the machine's computer broke");
}

async function lost(reason) {
  if (source) { source.close(); source = null; }
  attempts += 1;
  setOnline(false, reason);
  const pauseMs = Math.min(10000, 500 * 2 ** Math.min(attempts - 1, 5));
  clearTimeout(retryTimer);
  retryTimer = setTimeout(async () => {
    try {
      const session = await get("/api/session");
      if (!session.authenticated) { location.href = "/login?expired=1"; return; }
      connect();
    } catch (err) {
      lost(err.message);
    }
  }, pauseMs);
}

export function start() {
  connect();
  setInterval(() => {
    if (source && Date.now() - lastEventMs > QUIET_LIMIT_MS) lost("no news from the machine's computer for 6 s");
  }, 1000);
}
