// evovis dashboard: live rows from the event stream, and charts drawn by uPlot from data the
// page carries. Every refresh of a row is one request at a time: an event that arrives while
// its row is being fetched marks the row to fetch once more, so a busy queue cannot pile
// requests up (the complaint about dashboards whose polling outruns their answers).
(function () {
  "use strict";
  const palette = ["#0072b2", "#d55e00", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#646464", "#f0e442"];
  const inFlight = new Map(); // url -> "busy" | "again"

  function refresh(url, apply) {
    const state = inFlight.get(url);
    if (state) { inFlight.set(url, "again"); return; }
    inFlight.set(url, "busy");
    fetch(url, { credentials: "same-origin" })
      .then((r) => (r.ok ? r.text() : null))
      .then((html) => { if (html !== null) apply(html); })
      .catch(() => {})
      .finally(() => {
        const again = inFlight.get(url) === "again";
        inFlight.delete(url);
        if (again) refresh(url, apply);
      });
  }

  function replaceRow(id, url) {
    const row = document.getElementById(id);
    if (!row) return;
    refresh(url, (html) => {
      const t = document.createElement("tbody");
      t.innerHTML = html.trim();
      const fresh = t.firstElementChild;
      const old = document.getElementById(id);
      if (fresh && old) old.replaceWith(fresh);
    });
  }

  function replaceJobPage(job) {
    refresh("/jobs/" + job, (html) => {
      const doc = new DOMParser().parseFromString(html, "text/html");
      const fresh = doc.getElementById("job-live");
      const old = document.getElementById("job-live");
      if (fresh && old) {
        old.replaceWith(fresh);
        if (window.htmx) htmx.process(fresh);
        drawJobChart();
        linkFoxglove();
      }
    });
  }

  function live() {
    const jobPage = document.querySelector('[data-live="job"]');
    const jobsTable = document.querySelector('[data-live="jobs"]');
    const expTable = document.querySelector('[data-live="experiments"]');
    if (!jobPage && !jobsTable && !expTable) return;
    let url = "/api/v1/events";
    if (jobPage) url += "?job=" + jobPage.dataset.job;
    else if (jobsTable) url += "?experiment=" + jobsTable.dataset.experiment;
    const badge = document.getElementById("live");
    const source = new EventSource(url);
    source.onopen = () => { if (badge) { badge.textContent = "● live"; badge.classList.add("on"); } };
    source.onerror = () => { if (badge) { badge.textContent = "○ reconnecting"; badge.classList.remove("on"); } };
    const onEvent = (msg) => {
      let e;
      try { e = JSON.parse(msg.data); } catch (_) { return; }
      if (jobPage) { replaceJobPage(e.job_id); return; }
      if (jobsTable) {
        const counts = "counts-" + e.experiment_id;
        if (e.kind === "state" && document.getElementById(counts)) {
          refresh("/fragments/experiments/" + e.experiment_id + "/counts", (html) => {
            const box = document.createElement("div");
            box.innerHTML = html.trim();
            const old = document.getElementById(counts);
            if (box.firstElementChild && old) old.replaceWith(box.firstElementChild);
          });
        }
        if (document.getElementById("job-" + e.job_id)) replaceRow("job-" + e.job_id, "/fragments/jobs/" + e.job_id);
        else if (e.kind === "state" && e.state === "queued") location.reload();
      }
      if (expTable) {
        if (document.getElementById("experiment-" + e.experiment_id)) replaceRow("experiment-" + e.experiment_id, "/fragments/experiments/" + e.experiment_id);
      }
    };
    source.addEventListener("state", onEvent);
    source.addEventListener("step", onEvent);
  }

  function chart(el, title, xLabel, yLabel, x, series) {
    if (!window.uPlot || !el) return;
    el.innerHTML = "";
    const opts = {
      title: title,
      width: Math.min(el.clientWidth || 760, 900),
      height: 320,
      scales: { x: { time: false } },
      // Steps and actions are whole numbers: ticks at whole steps only.
      axes: [{ label: xLabel, incrs: [1, 2, 5, 10, 20, 50, 100] }, { label: yLabel, values: (u, v) => v.map((n) => n.toFixed(2)) }],
      series: [{ label: xLabel }],
      bands: [],
    };
    const data = [x];
    series.forEach((s, k) => {
      const colour = palette[k % palette.length];
      opts.series.push({ label: s.label, stroke: colour, width: 2, spanGaps: true });
      data.push(s.values);
      if (s.low && s.high) {
        opts.series.push({ label: s.label + " 95% low", stroke: colour + "55", width: 1, spanGaps: true });
        opts.series.push({ label: s.label + " 95% high", stroke: colour + "55", width: 1, spanGaps: true });
        data.push(s.low, s.high);
        const hi = data.length - 1;
        opts.bands.push({ series: [hi, hi - 1], fill: colour + "22" });
      }
    });
    new uPlot(opts, data, el);
  }

  function aligned(steps, pairs) {
    const at = new Map(pairs);
    return steps.map((k) => (at.has(k) ? at.get(k) : null));
  }

  function drawCurves() {
    const el = document.getElementById("curves");
    if (!el) return;
    const curves = JSON.parse(el.dataset.curves || "[]");
    if (!curves.length) { el.innerHTML = '<p class="muted">No validation score recorded yet.</p>'; return; }
    const steps = [...new Set(curves.flatMap((c) => c.steps))].sort((a, b) => a - b);
    chart(el, "validation MCC after k actions, per strategy", "actions taken", "validation MCC", steps,
      curves.map((c) => ({
        label: c.strategy,
        values: aligned(steps, c.steps.map((k, i) => [k, c.mean[i]])),
        low: aligned(steps, c.steps.map((k, i) => [k, c.low[i]])),
        high: aligned(steps, c.steps.map((k, i) => [k, c.high[i]])),
      })));
  }

  function drawJobChart() {
    const el = document.getElementById("job-chart");
    if (!el) return;
    const metrics = JSON.parse(el.dataset.metrics || "[]").filter((m) => m.eval_set === "validation" && m.name === "mcc");
    if (!metrics.length) return;
    const targets = [...new Set(metrics.map((m) => m.target))];
    const steps = [...new Set(metrics.map((m) => m.step))].sort((a, b) => a - b);
    chart(el, "validation MCC per target", "step", "validation MCC", steps,
      targets.map((t) => ({ label: t, values: aligned(steps, metrics.filter((m) => m.target === t).map((m) => [m.step, m.value])) })));
  }

  function linkFoxglove() {
    document.querySelectorAll("a[data-foxglove]").forEach((a) => {
      a.href = "https://app.foxglove.dev/?ds=remote-file&ds.url=" + encodeURIComponent(location.origin + a.dataset.foxglove);
    });
  }

  document.addEventListener("DOMContentLoaded", () => {
    live();
    // Tables first; charts once the page is in and the browser is idle.
    const draw = () => { drawCurves(); drawJobChart(); };
    if (window.requestIdleCallback) requestIdleCallback(draw, { timeout: 500 }); else setTimeout(draw, 0);
    linkFoxglove();
    document.body.addEventListener("htmx:afterRequest", (e) => {
      const path = e.detail.requestConfig && e.detail.requestConfig.path;
      if (path && path.endsWith("/cancel") && e.detail.successful) location.reload();
    });
  });
})();
