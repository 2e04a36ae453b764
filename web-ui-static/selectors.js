// The selected session's robot selectors (the signal's robot, the inspector's robot), filled
// from its config whenever the config is (re)read.

import { $, S } from "./state.js";

export function setupSessionControls() {
  const robots = S.config ? S.config.robots.map((r) => r.id) : [];
  const sig = $("signal-robot");
  const keep = sig.value;
  sig.innerHTML = `<option value="">all robots</option>` + robots.map((r) => `<option value="${r}">${r}</option>`).join("");
  if (robots.includes(keep)) sig.value = keep;
  const ir = $("insp-robot");
  const keepR = ir.value;
  ir.innerHTML = robots.map((r) => `<option value="${r}">${r}</option>`).join("");
  if (robots.includes(keepR)) ir.value = keepR;
  S.insp.robot = ir.value || null;
  S.insp.list = S.insp.one = S.insp.synapses = null;
}
