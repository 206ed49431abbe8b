<rts.PhysicalGameState width="7" height="7">
  <terrain>0000000000000000000000000000000000000000000000000</terrain>
  <players>
    <rts.Player ID="0" resources="5"/>
    <rts.Player ID="1" resources="5"/>
  </players>
  <units>
    <rts.units.Unit type="Worker" ID="1" player="0" x="2" y="3" resources="0" hitpoints="1"/>
    <rts.units.Unit type="Light" ID="2" player="1" x="4" y="3" resources="0" hitpoints="4"/>
  </units>
</rts.PhysicalGameState>
