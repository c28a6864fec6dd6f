// Replay viewer: a saved game (JSON lines, one step per line, overcooked_ai human-data schema)
// drawn with the same renderer as the play page.
import { BoardRenderer, loadSprites } from './render.js';

const $ = (id) => document.getElementById(id);
let sprites = null;
let steps = [];
let board = null;
let index = 0;
let timer = null;

function parseReplay(text) {
  // The server's last line ({"game_over": {...}}) holds no state: only steps are shown.
  const rows = text.split('\n').filter((l) => l.trim()).map((l) => JSON.parse(l))
    .filter((r) => !(r.game_over && r.state === undefined));
  if (!rows.length) throw new Error('empty replay');
  for (const r of rows) if (typeof r.state === 'string') r.state = JSON.parse(r.state);
  return rows;
}

function show(i) {
  index = Math.max(0, Math.min(i, steps.length - 1));
  const r = steps[index];
  board.draw(r.state);
  $('step').textContent = String(r.t ?? index);
  $('score').textContent = String(index > 0 ? steps[index - 1].score : 0);
  $('time-left').textContent = String(Math.ceil((r.time_left ?? 0) + (r.tick_ms ?? 150) / 1000 - 1e-9));
  $('scrub').value = String(index);
}

function load(name, text) {
  steps = parseReplay(text);
  const first = steps[0];
  const terrain = first.layout.map((row) => (Array.isArray(row) ? row : row.split('')));
  const layout = { terrain, width: terrain[0].length, height: terrain.length };
  const humanSeats = [0, 1].filter((k) => first[`player_${k}_is_human`]);
  const colors = ['blue', 'green'];
  board = new BoardRenderer($('board'), sprites, layout, colors);
  board.fit(window.innerWidth - 40, window.innerHeight - 220);
  $('replay-name').textContent = `${name} — ${first.layout_name}, humans in seats [${humanSeats}]`;
  $('steps').textContent = String(steps.length);
  $('scrub').max = String(steps.length - 1);
  $('status').textContent = `final score ${steps[steps.length - 1].score}`;
  show(0);
}

function togglePlay() {
  if (timer) {
    clearInterval(timer);
    timer = null;
    $('play').textContent = 'Play';
    return;
  }
  const tick = (steps[0]?.tick_ms ?? 150) / Number($('speed').value);
  timer = setInterval(() => {
    if (index >= steps.length - 1) { togglePlay(); return; }
    show(index + 1);
  }, tick);
  $('play').textContent = 'Pause';
}

async function main() {
  sprites = await loadSprites();
  const list = await fetch('/api/replays').then((r) => r.json()).catch(() => []);
  for (const r of list) {
    const o = document.createElement('option');
    o.value = r.name;
    const players = r.players.map((p) => (p.startsWith('ai:') ? p.slice(3) : p)).join(' + ');
    o.textContent = `${r.date} — ${r.title || r.layout} — ${players} — score ${r.score}`;
    $('replay-list').appendChild(o);
  }
  $('replay-list').addEventListener('change', async (e) => {
    if (!e.target.value) return;
    const text = await fetch(`/replays/${encodeURIComponent(e.target.value)}`).then((r) => r.text());
    load(e.target.value, text);
  });
  $('replay-file').addEventListener('change', async (e) => {
    const f = e.target.files[0];
    if (f) load(f.name, await f.text());
  });
  $('play').addEventListener('click', togglePlay);
  $('scrub').addEventListener('input', (e) => show(Number(e.target.value)));
  const q = new URLSearchParams(window.location.search).get('file');
  if (q) {
    const text = await fetch(`/replays/${encodeURIComponent(q)}`).then((r) => r.text());
    load(q, text);
  }
}

main().catch((err) => { $('status').textContent = `Error: ${err.message}`; });
