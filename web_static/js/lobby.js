// The lobby: offered layouts and partners from GET /api/lobby; starting a game opens /play.
const $ = (id) => document.getElementById(id);

function option(value, text) {
  const o = document.createElement('option');
  o.value = value;
  o.textContent = text;
  return o;
}

async function main() {
  const lobby = await fetch('/api/lobby').then((r) => r.json());
  const layoutSel = $('layout');
  for (const l of lobby.layouts) layoutSel.appendChild(option(l.name, `${l.title} (${l.name})`));
  const partnerSel = $('partner');
  const showRule = () => {
    const l = lobby.layouts.find((x) => x.name === layoutSel.value);
    const a = lobby.agents.find((x) => x.name === partnerSel.value);
    let text = l ? `In this kitchen: ${l.rule}` : '';
    if (a && a.old_dynamics !== undefined && l && a.old_dynamics !== l.old_dynamics) {
      text = `This partner was trained with the ${a.old_dynamics ? 'old' : 'new'} cooking rules, so the game uses them: `
        + (a.old_dynamics ? 'a full pot starts cooking by itself.' : 'press space at a full pot to start it.');
    }
    $('rule').textContent = text;
  };
  const fillPartners = () => {
    const layout = layoutSel.value;
    partnerSel.replaceChildren();
    for (const a of lobby.agents) {
      if (a.layouts.length === 0 || a.layouts.includes(layout)) partnerSel.appendChild(option(a.name, a.label));
    }
    partnerSel.appendChild(option('open', 'another person or bot (open seat)'));
    partnerSel.appendChild(option('watch', 'watch: greedy vs greedy'));
  };
  layoutSel.addEventListener('change', () => { fillPartners(); showRule(); });
  partnerSel.addEventListener('change', showRule);
  fillPartners();
  showRule();
  $('new-game').addEventListener('submit', (e) => {
    e.preventDefault();
    const q = new URLSearchParams({ layout: layoutSel.value, partner: partnerSel.value, seat: $('seat').value });
    window.location.href = `/play?${q}`;
  });
  $('join-game').addEventListener('submit', (e) => {
    e.preventDefault();
    const id = $('join-id').value.trim();
    if (id) window.location.href = `/play?${new URLSearchParams({ join: id })}`;
  });
  const open = $('open-games');
  if (lobby.open_games.length) {
    open.replaceChildren();
    for (const g of lobby.open_games) {
      const a = document.createElement('a');
      a.href = `/play?${new URLSearchParams({ join: g.game_id })}`;
      a.textContent = `${g.game_id} (${g.layout})`;
      open.appendChild(a);
      open.appendChild(document.createTextNode(' '));
    }
  }
  const replays = await fetch('/api/replays').then((r) => r.json()).catch(() => []);
  $('replay-count').textContent = `${replays.length} saved game${replays.length === 1 ? '' : 's'}`;
  const table = $('replays');
  if (replays.length) {
    const head = document.createElement('tr');
    for (const h of ['date', 'kitchen', 'players', 'score', '']) {
      const th = document.createElement('th');
      th.textContent = h;
      head.appendChild(th);
    }
    table.appendChild(head);
  }
  for (const r of replays.slice(0, 10)) {
    const tr = document.createElement('tr');
    const players = r.players.map((p) => (p.startsWith('ai:') ? p.slice(3) : p)).join(' + ');
    for (const c of [r.date, r.title || r.layout, players, String(r.score)]) {
      const td = document.createElement('td');
      td.textContent = c;
      tr.appendChild(td);
    }
    const td = document.createElement('td');
    const a = document.createElement('a');
    a.href = `/replay?${new URLSearchParams({ file: r.name })}`;
    a.textContent = 'watch';
    td.appendChild(a);
    tr.appendChild(td);
    table.appendChild(tr);
  }
}

main().catch((err) => { document.body.append(`Error: ${err.message}`); });
