// The sflm monitor's page: the status from the event stream (/api/events), the picture when a
// new one is drawn (/api/frame.jpg), and the controls, which POST one command each to
// /api/command with the token the run printed (?token=… in the address, kept for this tab).
'use strict';

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
if (params.has('token')) {
  sessionStorage.setItem('sflm-token', params.get('token'));
  // Out of the address bar, the history and any screenshot of the page.
  history.replaceState(null, '', location.pathname);
}
const token = sessionStorage.getItem('sflm-token') || '';
let control = false;
let nozzles = 0;
let pictureSeq = 0;
let pictureLoading = false;
let lastEvent = 0;
let editing = false;
let speedSource = '';
let runState = 'starting';

function setControl(on) {
  control = on;
  const access = $('access');
  access.textContent = on ? 'control' : (token ? 'view only: wrong token' : 'view only');
  access.className = 'pill ' + (on ? 'control' : 'view');
  document.querySelectorAll('button, input').forEach((b) => { b.disabled = !on; });
}

async function checkSession() {
  if (!token) { setControl(false); return; }
  try {
    const r = await fetch('/api/session', { headers: { 'X-Sflm-Token': token } });
    setControl(r.ok && (await r.json()).control === true);
  } catch (e) { setControl(false); }
}

async function send(command) {
  const reply = $('reply');
  try {
    const r = await fetch('/api/command', {
      method: 'POST',
      headers: { 'X-Sflm-Token': token, 'Content-Type': 'text/plain' },
      body: command,
    });
    const text = (await r.text()).trim();
    reply.textContent = r.ok ? 'sent: ' + command : text;
    reply.className = r.ok ? 'small' : 'small error';
    if (r.status === 401 || r.status === 403) checkSession();
  } catch (e) {
    reply.textContent = 'not sent: ' + e;
    reply.className = 'small error';
  }
}

function buildNozzles(n) {
  nozzles = n;
  const bar = $('bar');
  const list = $('nozzles');
  bar.replaceChildren();
  list.replaceChildren();
  for (let i = n; i >= 1; i--) {
    const seg = document.createElement('div');
    seg.className = 'seg';
    seg.id = 'seg-' + i;
    const fill = document.createElement('div');
    fill.className = 'fill';
    const label = document.createElement('span');
    label.textContent = i;
    seg.append(fill, label);
    bar.append(seg);

    const row = document.createElement('div');
    row.className = 'nozzle';
    row.id = 'nozzle-' + i;
    const num = document.createElement('span');
    num.className = 'num';
    num.textContent = i;
    const leaf = document.createElement('span');
    leaf.className = 'leaf';
    const modes = document.createElement('span');
    modes.className = 'modes buttons';
    for (const [word, value, shown] of [['on', 'force-on', 'on'], ['off', 'force-off', 'off'], ['auto', 'auto', 'auto']]) {
      const b = document.createElement('button');
      b.textContent = shown;
      b.dataset.cmd = 'nozzle ' + i + ' ' + word;
      b.dataset.value = value;
      b.disabled = !control;
      modes.append(b);
    }
    row.append(num, leaf, modes);
    list.append(row);
  }
}

function fmt(v, digits) { return (v === null || v === undefined || !isFinite(v)) ? '–' : v.toFixed(digits); }

function show(s) {
  const state = $('state');
  runState = s.state;
  state.textContent = s.state;
  state.className = 'pill ' + s.state;
  if (s.run && s.run.input) {
    $('run').textContent = s.run.input + ' → ' + s.run.outputs.join(', ');
    speedSource = s.run.speed_source;
    if (s.run.nozzles !== nozzles) buildNozzles(s.run.nozzles);
  }
  const st = s.status;
  if (st) {
    $('speed').textContent = fmt(st.speed_mps, 2) + ' m/s';
    $('speed-source').textContent = fmt(st.speed_mps * 3.6, 1) + ' km/h · from ' + speedSource;
    $('odometer').textContent = fmt(st.odometer_m, 1) + ' m';
    $('saving').textContent = st.saving === null ? '–' : fmt(100 * st.saving, 1) + ' %';
    const fs = $('failsafe');
    fs.textContent = st.fail_safe ? 'engaged: ' + st.fail_safe : (st.kind === 'stalled' ? 'stalled' : 'off');
    fs.className = 'value' + (st.fail_safe ? ' engaged' : '');
    st.sent.forEach((v, k) => {
      const i = k + 1;
      const seg = $('seg-' + i);
      if (!seg) return;
      seg.firstChild.style.height = (100 * Math.max(0, Math.min(1, v))) + '%';
      const forced = st.forced[k] || 'auto';
      seg.classList.toggle('forced', forced !== 'auto');
      seg.title = 'nozzle ' + i + ': ' + (v > 0 ? 'open' : 'closed') + (forced !== 'auto' ? ', ' + forced : '');
      const row = $('nozzle-' + i);
      row.querySelector('.leaf').replaceChildren(
        Object.assign(document.createElement('b'), { textContent: v >= 1 ? 'open' : (v > 0 ? fmt(100 * v, 0) + ' %' : 'closed') }),
        document.createTextNode(' · leaf ' + fmt(st.leaf_pct[k], 0) + ' %'));
      row.querySelectorAll('button').forEach((b) => b.classList.toggle('active', b.dataset.value === forced && forced !== 'auto'));
    });
    document.querySelectorAll('#master button').forEach((b) => {
      b.classList.toggle('active', b.dataset.value === st.master);
      b.classList.toggle('off', b.dataset.value === 'off');
    });
    if (!editing) {
      $('near').value = fmt(st.canopy_band_m[0], 2);
      $('far').value = fmt(st.canopy_band_m[1], 2);
    }
  }
  if (!editing && s.threshold_pct !== null) $('threshold').value = s.threshold_pct;
  const list = $('events');
  for (const e of s.events) {
    if (e.seq <= lastEvent) continue;
    lastEvent = e.seq;
    const li = document.createElement('li');
    li.textContent = e.text;
    li.value = e.seq;
    if (e.text.startsWith('warning') || e.text.startsWith('command refused')) li.className = 'warning';
    list.prepend(li);
    while (list.children.length > 40) list.lastChild.remove();
  }
  const lost = s.dropped_updates + s.pictures_skipped;
  $('drops').textContent = lost ? lost + ' updates or pictures left out so that the valves never wait' : '';
  if (s.picture > pictureSeq && !pictureLoading) {
    pictureLoading = true;
    pictureSeq = s.picture;
    $('picture').src = '/api/frame.jpg?n=' + s.picture;
  }
}

function connect() {
  const events = new EventSource('/api/events');
  events.addEventListener('status', (m) => show(JSON.parse(m.data)));
  // The run's process ends with the run: after its end the page keeps what it last showed.
  events.onerror = () => {
    const ended = runState === 'closed' || runState === 'finished';
    $('state').textContent = ended ? 'ended' : 'reconnecting';
    if (ended) events.close();
  };
}

document.addEventListener('DOMContentLoaded', () => {
  const img = $('picture');
  img.addEventListener('load', () => { pictureLoading = false; $('no-picture').hidden = true; });
  img.addEventListener('error', () => { pictureLoading = false; });
  document.body.addEventListener('click', (e) => {
    const b = e.target.closest('button[data-cmd]');
    if (b && control) send(b.dataset.cmd);
  });
  for (const id of ['threshold', 'near', 'far']) {
    $(id).addEventListener('focus', () => { editing = true; });
    $(id).addEventListener('blur', () => { editing = false; });
  }
  $('threshold-form').addEventListener('submit', (e) => { e.preventDefault(); send('threshold ' + $('threshold').value); });
  $('canopy-form').addEventListener('submit', (e) => { e.preventDefault(); send('canopy ' + $('near').value + ' ' + $('far').value); });
  $('canopy-auto').addEventListener('click', () => send('canopy auto'));
  $('mark-form').addEventListener('submit', (e) => {
    e.preventDefault();
    const text = $('mark').value.trim();
    if (text) { send('mark ' + text); $('mark').value = ''; }
  });
  setControl(false);
  checkSession();
  connect();
});
