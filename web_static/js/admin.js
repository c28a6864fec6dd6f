// The admin page: the token is typed in (never stored), and every data request sends it as
// `Authorization: Bearer …`. Shows each study's progress per layout, its participants (stage,
// round, last activity, flags, live game; 100 a page), the balance table and the server's metrics;
// refreshed every 5 s.
const $ = (id) => document.getElementById(id);
let token = '';
const offsets = {};  // per study: the first participant shown

function el(tag, text) {
  const e = document.createElement(tag);
  if (text !== undefined) e.textContent = String(text);
  return e;
}

function table(headers, rows) {
  const t = el('table');
  const head = el('tr');
  for (const h of headers) head.appendChild(el('th', h));
  t.appendChild(head);
  for (const r of rows) {
    const tr = el('tr');
    for (const c of r) tr.appendChild(el('td', c));
    t.appendChild(tr);
  }
  return t;
}

async function get(path) {
  const r = await fetch(path, { headers: { Authorization: `Bearer ${token}` } });
  if (r.status !== 200) throw new Error(`${path}: ${r.status} ${await r.text()}`);
  return r.json();
}

async function refresh() {
  try {
    const studies = await get('/api/admin/studies');
    const box = $('studies');
    box.replaceChildren();
    for (const s of studies) {
      const panel = el('section');
      panel.className = 'panel';
      panel.appendChild(el('h2', `${s.title} (${s.id})`));
      panel.appendChild(table(['layout', 'quota', 'completed'], s.layouts.map((l) => [l.name, l.quota, l.completed])));
      panel.appendChild(el('h3', 'Participants by status / stage'));
      panel.appendChild(table(['status/stage', 'count'], Object.entries(s.participants)));
      panel.appendChild(el('h3', 'Trials'));
      panel.appendChild(table(['status', 'trials', 'steps'], Object.entries(s.trials).map(([k, v]) => [k, v.trials, v.steps])));
      const page = await get(`/api/admin/studies/${encodeURIComponent(s.id)}/participants?offset=${offsets[s.id] || 0}&limit=100`);
      const people = page.participants;
      panel.appendChild(el('h3', `Participants ${page.total ? page.offset + 1 : 0}–${page.offset + people.length} of ${page.total}`));
      const nav = el('p');
      for (const [label, to] of [['previous 100', Math.max(0, page.offset - 100)], ['next 100', page.offset + 100]]) {
        const b = el('button', label);
        b.disabled = to === page.offset || to >= page.total;
        b.addEventListener('click', () => { offsets[s.id] = to; refresh(); });
        nav.appendChild(b);
      }
      panel.appendChild(nav);
      panel.appendChild(table(['id', 'status', 'stage', 'round', 'attempt', 'layout', 'rounds done', 'idle (s)', 'focus losses', 'live game', 'flags'],
        people.map((p) => [p.id, p.status, p.stage, p.round, p.attempt, p.layout, p.main_rounds_done, p.idle_s, p.focus_losses,
          p.live_game || '', [p.test ? 'test' : '', p.exclusion].filter(Boolean).join('; ')])));
      panel.appendChild(el('h3', 'Balance (order rows per layout)'));
      panel.appendChild(table(['layout', 'row', 'count'], s.balance.rows.map((r) => [r.layout, r.row, r.count])));
      panel.appendChild(table(['layout', 'agent type', 'seed', 'count'], s.balance.seeds.map((r) => [r.layout, r.agent_type, r.seed, r.count])));
      box.appendChild(panel);
    }
    $('metrics').textContent = JSON.stringify(await get('/api/admin/metrics'), null, 2);
    $('metrics-box').hidden = false;
    $('error').textContent = '';
    $('updated').textContent = `updated ${new Date().toLocaleTimeString()}`;
  } catch (e) {
    $('error').textContent = e.message;
  }
}

$('login').addEventListener('submit', (e) => {
  e.preventDefault();
  token = $('token').value.trim();
  refresh();
  setInterval(refresh, 5000);
});
