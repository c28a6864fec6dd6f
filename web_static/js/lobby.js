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
  const fillPartners = () => {
    const layout = layoutSel.value;
    partnerSel.replaceChildren();
    for (const a of lobby.agents) {
      if (a.layouts.length === 0 || a.layouts.includes(layout)) partnerSel.appendChild(option(a.name, a.label));
    }
    partnerSel.appendChild(option('open', 'another person or bot (open seat)'));
    partnerSel.appendChild(option('watch', 'watch: greedy vs greedy'));
  };
  layoutSel.addEventListener('change', fillPartners);
  fillPartners();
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
}

main().catch((err) => { document.body.append(`Error: ${err.message}`); });
