// The classifier model card on the Images page: the model in use, the checkpoints in the models folder with the
// figures found beside each (training and evaluation), and the switch (from the next tray on) and back.
import { get, post, role } from "./api.js";
import { $, el, figures, fmt, reportTo, say } from "./ui.js";

let lastKey = null;

const pct = (v) => (typeof v === "number" ? `${(100 * v).toFixed(2)} %` : "–");

function describe(model) {
  const f = model.figures || {};
  const lines = [];
  if (f.eval) {
    const cull = typeof f.eval.cull_decision_accuracy === "number" ? `, cull decision ${pct(f.eval.cull_decision_accuracy)}` : "";
    lines.push(`eval accuracy ${pct(f.eval.accuracy)}${cull} on ${f.eval.images ?? "?"} cells (${f.eval.data ?? "?"}; ${f.eval.kind ?? "?"})`);
  }
  if (f.training) lines.push(`validation accuracy ${pct(f.training.best_val_acc)} after training on ${f.training.train_images ?? "?"} cells`);
  if (!lines.length) lines.push("no figures beside this checkpoint: evaluate it first (cullreplant eval)");
  return lines;
}

async function refresh() {
  const answer = await get("/api/models");
  figures($("#model-state"), [
    ["In use", answer.current, "model-current"],
    ["From the next tray", answer.pending || "–", "model-pending"],
    ["Previous", answer.previous || "–", "model-previous"],
  ]);
  const operator = role() === "operator";
  $("#model-back").disabled = !operator || !answer.previous;
  const items = answer.available.map((model) => el("li", { "data-model": model.name },
    el("b", { text: model.name }), ` (${fmt(model.size_mb, 1, "MB")})`,
    el("ul", {}, describe(model).map((text) => el("li", { text }))),
    el("button", {
      type: "button", class: "small", text: "Switch to this model", "data-operator": true, disabled: !operator,
      onclick: () => switchTo(model.name),
    })));
  $("#model-list").replaceChildren(...(items.length ? items : [el("li", { text: `No checkpoints in ${answer.folder}.` })]));
}

async function switchTo(name) {
  try {
    const answer = await post("/api/models/switch", { model: name });
    say($("#model-message"), `From the next tray on: ${answer.models.pending}.`, "ok");
    await refresh();
  } catch (err) {
    say($("#model-message"), `Not switched: ${err.message}`, "error");
  }
}

export function init() {
  $("#model-back").addEventListener("click", () => switchTo("previous"));
  refresh().catch(reportTo("#model-message"));
}

export function render(snapshot) {
  const model = snapshot.review && snapshot.review.model;
  const key = model ? `${model.current}|${model.pending}|${model.previous}` : null;
  if (key !== lastKey) {
    lastKey = key;
    refresh().catch(reportTo("#model-message"));
  }
}
