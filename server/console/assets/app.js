// mtmarl console: draws each page from the coordinator's /api/ JSON and
// polls it while the page is visible (docs/console.md). No framework; uPlot
// (vendored, /static/uplot.min.js) draws the curves.
'use strict';

const POLL_MS = 5000;
const FINAL = new Set(['SUCCEEDED', 'FAILED', 'CANCELLED', 'UPSTREAM_FAILED']);
// Okabe-Ito palette: distinguishable with the common colour-vision deficits.
const PALETTE = ['#0072B2', '#D55E00', '#009E73', '#CC79A7', '#E69F00',
                 '#56B4E9', '#000000', '#F0E442'];

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'text') e.textContent = v;
    else if (k === 'onchange' || k === 'onclick') e[k] = v;
    else e.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined) continue;
    e.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return e;
}

async function api(path) {
  const r = await fetch('/api/' + path, {credentials: 'same-origin'});
  if (r.status === 401) {
    location.href = '/login?next=' + encodeURIComponent(location.pathname + location.search);
    throw new Error('signed out');
  }
  const body = await r.json();
  if (!r.ok) throw new Error(body.error || r.statusText);
  return body;
}

const param = (k) => new URLSearchParams(location.search).get(k);
function setParam(k, v) {
  const q = new URLSearchParams(location.search);
  if (v === null || v === '') q.delete(k); else q.set(k, v);
  history.replaceState(null, '', location.pathname + '?' + q.toString());
}
const num = (x) => Number(x || 0);
const fmt = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x)) ? '–' : Number(x).toFixed(d);
const axesOf = (j) => { try { return JSON.parse(j.axes_json || '{}'); } catch (e) { return {}; } };
const show = (v) => typeof v === 'string' ? v : JSON.stringify(v);
function when(ms) {
  ms = num(ms);
  return ms ? new Date(ms).toISOString().replace('T', ' ').slice(0, 19) + 'Z' : '–';
}
function duration(ms) {
  if (!Number.isFinite(ms) || ms < 0) return '–';
  const s = Math.round(ms / 1000);
  if (s < 90) return s + ' s';
  if (s < 5400) return Math.round(s / 60) + ' min';
  return (s / 3600).toFixed(1) + ' h';
}
function stateBadge(state, label) {
  return el('span', {class: 'state s-' + state, 'data-state': state}, label || state);
}
function crumbs(...items) {
  const c = document.getElementById('crumbs');
  c.replaceChildren(...items.map((x) => el('span', {}, ' / ', x)));
}
function tabs(id, current) {
  const link = (path, text) => el('a', {href: path + '?id=' + encodeURIComponent(id),
                                        'aria-current': current === path ? 'page' : null}, text);
  return el('nav', {class: 'tabs', 'aria-label': 'Sweep views'},
            link('/sweep', 'Cells'), link('/curves', 'Training curves'),
            link('/results', 'Results'));
}
function table(head, rows, attrs) {
  return el('table', attrs || {},
            el('thead', {}, el('tr', {}, head.map((h) => el('th', {scope: 'col'}, h)))),
            el('tbody', {}, rows));
}
function select(label, id, options, value, onchange) {
  return el('label', {for: id}, label + ' ',
            el('select', {id, onchange: (e) => onchange(e.target.value)},
               options.map((o) => el('option', {value: o, selected: o === value}, o || '(none)'))));
}

// ---- pages -----------------------------------------------------------------

async function sweepsPage(main) {
  crumbs();
  document.title = 'Sweeps · mtmarl console';
  const data = await api('sweeps');
  const now = num(data.now_ms);
  const rows = data.sweeps.map(({sweep: s, kinds}) => {
    const total = Object.values(kinds).reduce((a, k) => a + k.total, 0);
    const done = Object.values(kinds).reduce((a, k) => a + k.done, 0);
    const elapsed = now - num(s.created_at_ms);
    const eta = done > 0 && done < total ? elapsed * (total - done) / done : NaN;
    const states = Object.entries(s.jobs_by_state || {}).sort()
      .map(([st, n]) => stateBadge(st, st + ' ' + n));
    return el('tr', {'data-sweep': s.name || s.id},
      el('th', {scope: 'row'}, el('a', {href: '/sweep?id=' + encodeURIComponent(s.id)}, s.name || s.id)),
      el('td', {}, s.env),
      el('td', {'data-status': s.status}, s.status),
      el('td', {}, ['COLLECT', 'TRAIN', 'EVAL'].map((k) => el('div', {class: 'kind', 'data-kind': k},
        el('span', {class: 'kind-name'}, k.toLowerCase()),
        el('progress', {max: kinds[k].total || 1, value: kinds[k].done,
                        'aria-label': k.toLowerCase() + ' jobs done'}),
        el('span', {class: 'count'}, kinds[k].done + '/' + kinds[k].total)))),
      el('td', {}, done >= total ? 'done' : duration(eta)),
      el('td', {class: 'states'}, states));
  });
  main.replaceChildren(el('h1', {}, 'Sweeps'),
    data.sweeps.length ? table(['Sweep', 'Env', 'Status', 'Progress per kind', 'ETA', 'Jobs by state'],
                               rows, {id: 'sweeps'})
                       : el('p', {}, 'No sweeps yet. Submit one with mtctl submit.'),
    el('p', {class: 'note'}, 'ETA: the remaining jobs at the average rate since the sweep was submitted.'));
}

async function sweepPage(main) {
  const id = param('id');
  const data = await api('sweep?id=' + encodeURIComponent(id));
  const s = data.sweep;
  document.title = (s.name || s.id) + ' · mtmarl console';
  crumbs(s.name || s.id);
  const axes = (s.axes || []).filter((a) => a !== 'seed');
  const rowAxis = axes.includes(param('rows')) ? param('rows') : (axes[0] || '');
  const colAxis = axes.includes(param('cols')) ? param('cols') : (axes[1] || '');
  // Cells: one per cell id; each holds its train and eval jobs (over seeds).
  const cells = new Map();
  const collects = [];
  for (const j of data.jobs) {
    if (j.kind === 'COLLECT') { collects.push(j); continue; }
    const a = axesOf(j);
    const key = show(a[rowAxis]) + '\u0000' + show(a[colAxis]);
    if (!cells.has(key)) cells.set(key, {r: show(a[rowAxis]), c: show(a[colAxis]), jobs: []});
    cells.get(key).jobs.push({...j, axes: a});
  }
  const rowVals = [...new Set([...cells.values()].map((x) => x.r))].sort();
  const colVals = [...new Set([...cells.values()].map((x) => x.c))].sort();
  const jobBadge = (j) => el('a', {href: '/job?id=' + encodeURIComponent(j.id), class: 'job',
                                    id: 'job-' + j.id, 'data-state': j.state, 'data-kind': j.kind,
                                    title: j.id + ': ' + j.state},
    stateBadge(j.state, j.kind.toLowerCase() +
               (j.axes.seed !== undefined ? ' s' + j.axes.seed : '') + ' ' + j.state.toLowerCase()));
  const grid = table([colAxis ? rowAxis + ' \\ ' + colAxis : rowAxis, ...colVals.map((c) => colAxis ? c : 'jobs')],
    rowVals.map((r) => el('tr', {}, el('th', {scope: 'row'}, r),
      colVals.map((c) => {
        const cell = cells.get(r + '\u0000' + c);
        return el('td', {class: 'cell'}, cell ? cell.jobs.sort((a, b) => (a.kind + a.id).localeCompare(b.kind + b.id)).map(jobBadge) : '');
      }))), {id: 'grid', class: 'grid'});
  const failed = new Map(data.failures.map((f) => [f.job, f.log_tail]));
  const failures = data.jobs.filter((j) => failed.has(j.id)).map((j) => el('li', {'data-job': j.id},
    el('a', {href: '/job?id=' + encodeURIComponent(j.id)}, j.id), ' ', stateBadge(j.state),
    j.lost_count ? ' lost ' + j.lost_count + '×' : '', ' ', j.message || '',
    el('pre', {class: 'log'}, failed.get(j.id).join('\n'))));
  const controls = el('div', {class: 'controls'},
    select('Rows', 'rows', axes, rowAxis, (v) => { setParam('rows', v); refresh(); }),
    select('Columns', 'cols', ['', ...axes], colAxis, (v) => { setParam('cols', v); refresh(); }));
  main.replaceChildren(el('h1', {}, 'Sweep ', s.name || s.id), tabs(s.id, '/sweep'),
    el('p', {}, 'Status ', el('strong', {id: 'sweep-status'}, s.status), ' · ',
       fmt(100 * (s.progress || 0), 0), '% · collect jobs: ',
       collects.map((j) => jobBadge({...j, axes: {}}))),
    controls, grid,
    el('h2', {}, 'Failed and lost jobs'),
    failures.length ? el('ul', {id: 'failures', class: 'failures'}, failures) : el('p', {}, 'None.'));
}

let logFollow = null;
async function jobPage(main) {
  const id = param('id');
  const {detail} = await api('job?id=' + encodeURIComponent(id));
  const j = detail.job;
  document.title = j.id + ' · mtmarl console';
  crumbs(j.id);
  const p = j.progress || {};
  const attempts = detail.attempts.map((a) => {
    let prov = {};
    try { prov = JSON.parse(a.provenance_json || '{}'); } catch (e) { /* older rows */ }
    return el('tr', {'data-attempt': a.attempt},
      el('td', {}, a.attempt), el('td', {}, a.worker_id), el('td', {}, a.outcome),
      el('td', {}, when(a.started_at_ms)), el('td', {}, when(a.ended_at_ms)),
      el('td', {}, a.exit_code), el('td', {}, a.message),
      el('td', {}, Object.keys(prov).length ?
        el('details', {}, el('summary', {}, prov.commit ? String(prov.commit).slice(0, 12) : 'provenance'),
           el('pre', {}, JSON.stringify(prov, null, 2))) : '–'));
  });
  const ckpts = detail.checkpoints.map((c) => el('tr', {},
    el('td', {}, c.id), el('td', {}, num(c.step)), el('td', {}, c.has_score ? fmt(c.score) : '–'),
    el('td', {}, c.state), el('td', {}, when(c.created_at_ms))));
  const log = el('pre', {id: 'log', class: 'log', tabindex: 0, 'aria-label': 'log tail', 'aria-live': 'off'});
  main.replaceChildren(el('h1', {}, 'Job ', j.id),
    el('dl', {class: 'facts'},
      el('dt', {}, 'State'), el('dd', {}, stateBadge(j.state)),
      el('dt', {}, 'Kind'), el('dd', {}, j.kind),
      el('dt', {}, 'Worker'), el('dd', {}, j.worker_id || '–'),
      el('dt', {}, 'Progress'), el('dd', {}, num(p.step) + (num(p.total_steps) ? '/' + num(p.total_steps) : ''),
                                     p.phase ? ' · ' + p.phase : ''),
      el('dt', {}, 'Axes'), el('dd', {}, j.axes_json || '{}'),
      el('dt', {}, 'Retries used'), el('dd', {}, 'errors ' + j.error_count + '/' + j.max_error_retries +
                                           ', lost ' + j.lost_count + '/' + j.max_lost_retries),
      el('dt', {}, 'Message'), el('dd', {}, j.message || '–')),
    el('h2', {}, 'Attempts'),
    table(['#', 'Worker', 'Outcome', 'Started', 'Ended', 'Exit', 'Message', 'Provenance'], attempts, {id: 'attempts'}),
    el('h2', {}, 'Checkpoints'),
    ckpts.length ? table(['Id', 'Step', 'Score', 'State', 'Created'], ckpts, {id: 'checkpoints'}) : el('p', {}, 'None.'),
    el('h2', {}, 'Log'), log);
  // The log follows: each poll asks only for lines after the last seen.
  logFollow = {job: id, after: 0, el: log, lines: []};
  await followLog();
}
async function followLog() {
  if (!logFollow) return;
  const f = logFollow;
  const r = await api('logs?job=' + encodeURIComponent(f.job) + '&after=' + f.after);
  f.after = num(r.last_seq);
  for (const l of r.lines || []) f.lines.push(l.line);
  if (f.lines.length > 2000) f.lines.splice(0, f.lines.length - 2000);
  const atEnd = f.el.scrollTop + f.el.clientHeight >= f.el.scrollHeight - 4;
  f.el.textContent = f.lines.join('\n');
  if (atEnd) f.el.scrollTop = f.el.scrollHeight;
}

// Mean and standard error of the mean over the values (ddof 1).
function meanStderr(v) {
  const n = v.length;
  const m = v.reduce((a, b) => a + b, 0) / n;
  if (n < 2) return [m, 0];
  const sd = Math.sqrt(v.reduce((a, b) => a + (b - m) * (b - m), 0) / (n - 1));
  return [m, sd / Math.sqrt(n)];
}

async function curvesPage(main) {
  const id = param('id');
  const [{sweep: s}, data] = await Promise.all([api('sweep?id=' + encodeURIComponent(id)),
                                                api('sweep_metrics?id=' + encodeURIComponent(id))]);
  document.title = 'Curves · ' + (s.name || s.id);
  crumbs(el('a', {href: '/sweep?id=' + encodeURIComponent(s.id)}, s.name || s.id), 'curves');
  const keys = [...new Set(data.jobs.flatMap((j) => (j.metrics.points || []).map((p) => p.key)))].sort();
  const axes = (s.axes || []).filter((a) => a !== 'seed');
  const key = keys.includes(param('metric')) ? param('metric') : keys[0];
  const by = axes.includes(param('by')) ? param('by') : (axes[0] || '');
  const controls = el('div', {class: 'controls'},
    select('Metric', 'metric', keys, key, (v) => { setParam('metric', v); refresh(); }),
    select('Group and colour by', 'by', axes, by, (v) => { setParam('by', v); refresh(); }));
  const figure = el('figure', {id: 'curves'});
  main.replaceChildren(el('h1', {}, 'Training curves'), tabs(s.id, '/curves'), controls, figure);
  if (!key) { figure.append(el('p', {}, 'No train job has reported a metric yet.')); return; }
  // group -> step -> [values over the group's jobs (seeds)]
  const groups = new Map();
  for (const j of data.jobs) {
    const g = show(axesOf(j)[by]);
    if (!groups.has(g)) groups.set(g, new Map());
    for (const p of j.metrics.points || []) {
      if (p.key !== key) continue;
      const st = num(p.step);
      if (!groups.get(g).has(st)) groups.get(g).set(st, []);
      groups.get(g).get(st).push(p.value);
    }
  }
  const steps = [...new Set([...groups.values()].flatMap((m) => [...m.keys()]))].sort((a, b) => a - b);
  const names = [...groups.keys()].sort();
  const series = [{label: 'step'}];
  const cols = [steps];
  const bands = [];
  const summary = [];
  names.forEach((g, i) => {
    const colour = PALETTE[i % PALETTE.length];
    const m = [], lo = [], hi = [];
    for (const st of steps) {
      const v = groups.get(g).get(st);
      if (!v) { m.push(null); lo.push(null); hi.push(null); continue; }
      const [mean, se] = meanStderr(v);
      m.push(mean); lo.push(mean - se); hi.push(mean + se);
    }
    const base = cols.length;
    cols.push(m, lo, hi);
    series.push({label: by + '=' + g, stroke: colour, width: 2, spanGaps: true},
                {label: '−stderr', stroke: colour + '55', width: 1, spanGaps: true},
                {label: '+stderr', stroke: colour + '55', width: 1, spanGaps: true});
    bands.push({series: [base + 2, base + 1], fill: colour + '22'});
    const last = m.filter((x) => x !== null);
    summary.push(el('tr', {'data-group': g}, el('th', {scope: 'row'}, el('span', {class: 'swatch', style: 'background:' + colour}), by + '=' + g),
      el('td', {}, Math.max(...[...groups.get(g).values()].map((v) => v.length), 0)),
      el('td', {'data-last': last.length ? last[last.length - 1] : ''}, fmt(last[last.length - 1]))));
  });
  const width = Math.max(300, Math.min(1100, main.clientWidth - 20));
  /* global uPlot */
  new uPlot({title: key + ' (mean ± stderr over seeds)', width, height: 360, series, bands,
             scales: {x: {time: false}}, axes: [{label: 'step'}, {label: key}]}, cols, figure);
  figure.append(el('figcaption', {}, key + ' by ' + by + ': mean over the seeds of each group, band ± standard error.'),
    table(['Group', 'Seeds', 'Last mean'], summary, {id: 'curve-groups'}));
}

// Result keys are JSON values ("\"oryx\"", "5"); shown without quotes.
function keyText(v) {
  if (v === undefined) return '';
  try { return show(JSON.parse(v)); } catch (e) { return v; }
}

async function resultsPage(main) {
  const id = param('id');
  const {sweep: s} = await api('sweep?id=' + encodeURIComponent(id));
  document.title = 'Results · ' + (s.name || s.id);
  crumbs(el('a', {href: '/sweep?id=' + encodeURIComponent(s.id)}, s.name || s.id), 'results');
  const metric = param('metric') || 'normalized_return';
  const split = param('split') || 'test';
  const byTask = param('by_task') === '1';
  const r = await api('results?sweep=' + encodeURIComponent(s.id) + '&metric=' + encodeURIComponent(metric) +
                      '&split=' + encodeURIComponent(split === 'all' ? '' : split) + (byTask ? '&by_task=1' : ''));
  const keys = [...new Set(r.rows.flatMap((x) => Object.keys(x.key)))].sort();
  const pr = keys.includes(param('prow')) ? param('prow') : '';
  const pc = keys.includes(param('pcol')) ? param('pcol') : '';
  const controls = el('div', {class: 'controls'},
    select('Metric', 'metric', ['normalized_return', 'return'], metric, (v) => { setParam('metric', v); refresh(); }),
    select('Split', 'split', ['test', 'train', 'all'], split, (v) => { setParam('split', v); refresh(); }),
    select('Tasks', 'by_task', ['averaged', 'per task'], byTask ? 'per task' : 'averaged',
           (v) => { setParam('by_task', v === 'per task' ? '1' : ''); refresh(); }),
    select('Pivot rows', 'prow', ['', ...keys], pr, (v) => { setParam('prow', v); refresh(); }),
    select('Pivot columns', 'pcol', ['', ...keys], pc, (v) => { setParam('pcol', v); refresh(); }));
  const rows = r.rows.map((x) => el('tr', {'data-mean': x.mean},
    keys.map((k) => el('td', {'data-key': k}, keyText(x.key[k]))),
    el('td', {}, x.n), el('td', {class: 'mean'}, fmt(x.mean, 4)), el('td', {}, fmt(x.std, 4)),
    el('td', {}, fmt(x.stderr, 4))));
  const parts = [el('h1', {}, 'Results'), tabs(s.id, '/results'), controls,
    el('p', {class: 'note'}, 'Grouped by ', (r.group_by || []).join(', ') || '–',
       ': per eval job the mean over the split\u2019s tasks, then n, mean, std (ddof 1) and stderr over the group (as mtctl results).'),
    r.rows.length ? table([...keys, 'n', 'mean', 'std', 'stderr'], rows, {id: 'results'}) : el('p', {}, 'No results yet.')];
  if (pr && pc) {
    const rv = [...new Set(r.rows.map((x) => x.key[pr]))].sort();
    const cv = [...new Set(r.rows.map((x) => x.key[pc]))].sort();
    const at = (a, b) => r.rows.filter((x) => x.key[pr] === a && x.key[pc] === b);
    parts.push(el('h2', {}, 'Pivot'), table([pr + ' \\ ' + pc, ...cv.map(keyText)], rv.map((a) => el('tr', {},
      el('th', {scope: 'row'}, keyText(a)), cv.map((b) => {
        const hit = at(a, b);
        return el('td', {}, hit.map((x) => fmt(x.mean, 3) + ' ± ' + fmt(x.stderr, 3)).join('; '));
      }))), {id: 'pivot'}));
  }
  main.replaceChildren(...parts);
}

// ---- routing and polling ---------------------------------------------------

const PAGES = {'/': sweepsPage, '/sweep': sweepPage, '/job': jobPage, '/curves': curvesPage,
               '/results': resultsPage};
let busy = false;
async function refresh(poll) {
  if (busy) return;
  busy = true;
  const main = document.getElementById('main');
  const live = document.getElementById('live');
  try {
    if (poll && logFollow) await followLog();
    else await (PAGES[location.pathname] || sweepsPage)(main);
    live.textContent = 'updated ' + new Date().toLocaleTimeString();
    document.body.dataset.loaded = (num(document.body.dataset.loaded) + 1).toString();
  } catch (e) {
    live.textContent = 'error: ' + e.message;
  } finally {
    busy = false;
  }
}
// Pages with selections keep them (the controls' values live in the URL);
// the job page only appends new log lines and rereads its facts less often.
let tick = 0;
setInterval(() => {
  if (document.visibilityState !== 'visible') return;
  tick++;
  const active = document.activeElement;
  if (active && active.tagName === 'SELECT') return;  // do not yank an open menu
  refresh(location.pathname === '/job' && tick % 3 !== 0);
}, POLL_MS);
refresh(false);
