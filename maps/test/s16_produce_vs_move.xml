<rts.PhysicalGameState width="7" height="7">
  <terrain>0000000000000000000000000000000000000000000000000</terrain>
  <players>
    <rts.Player ID="0" resources="5"/>
    <rts.Player ID="1" resources="5"/>
  </players>
  <units>
    <rts.units.Unit type="Base" ID="1" player="0" x="1" y="3" resources="0" hitpoints="10"/>
    <rts.units.Unit type="Worker" ID="2" player="1" x="3" y="3" resources="0" hitpoints="1"/>
  </units>
</rts.PhysicalGameState>
