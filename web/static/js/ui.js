// Small DOM helpers shared by the panels.
const SVG_NS = "http://www.w3.org/2000/svg";

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  setAttrs(node, attrs);
  node.append(...children.flat().filter((c) => c !== null && c !== undefined && c !== false));
  return node;
}

export function svg(tag, attrs = {}, ...children) {
  const node = document.createElementNS(SVG_NS, tag);
  setAttrs(node, attrs);
  node.append(...children.flat().filter((c) => c !== null && c !== undefined));
  return node;
}

function setAttrs(node, attrs) {
  for (const [key, value] of Object.entries(attrs)) {
    if (value === null || value === undefined || value === false) continue;
    if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : value);
  }
}

export const $ = (selector, root = document) => root.querySelector(selector);
export const $$ = (selector, root = document) => [...root.querySelectorAll(selector)];

export function fmt(value, digits = 1, unit = "") {
  if (value === null || value === undefined || Number.isNaN(value)) return "–";
  const text = typeof value === "number" ? value.toFixed(digits) : String(value);
  return unit ? `${text} ${unit}` : text;
}

export function clock(t_s) {
  if (!t_s) return "–";
  const d = new Date(t_s * 1000);
  return d.toLocaleString(undefined, { dateStyle: "short", timeStyle: "medium" });
}

// a message line's text and kind (ok, error, busy); its other classes (where it sits) are kept
export function say(node, text, kind = "") {
  node.textContent = text || "";
  node.classList.remove("ok", "error", "busy");
  node.classList.add("message");
  if (kind) node.classList.add(kind);
}

export function figures(dl, rows) {
  dl.replaceChildren(...rows.flatMap(([label, value, id]) => [el("dt", { text: label }), el("dd", { text: value, "data-figure": id || label })]));
}

// a table's header row from its column names
export const headRow = (names) => el("tr", {}, names.map((name) => el("th", { text: name })));

// a .catch() handler that shows a failed call's message in the panel's message line
export const reportTo = (selector) => (err) => say($(selector), err.message, "error");
